"""Model identification (pcr_core.calibration*, ``pcr calibrate plan|fit``): synthetic robots with
known parameters (the real statics generate the data), the sensitivities against finite differences
of the full solve, what the data cannot identify, bad input, and the command line end to end.
No DDS, no subprocesses."""

from __future__ import annotations

import dataclasses
import json
from importlib.metadata import EntryPoint

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcr_core.calibration import Samples, fit, load_samples
from pcr_core.calibration_data import load_recording, write_recording
from pcr_core.calibration_params import apply, parse_parameters, values_of
from pcr_core.calibration_plan import plan, waypoint_rows, write_waypoints
from pcr_core.calibration_sensitivity import PoseModel
from pcr_core.cli import main as cli_main
from pcr_core.closed_chain import ParallelRobot
from pcr_core.config import RobotConfig
from pcr_core.errors import PCRInputError
from pcr_core.lie import so3_log

#: the paper's discretisation (few unknowns: fast), with gravity so that the mass acts
START = dataclasses.replace(RobotConfig.from_preset("paper"), gravity=(0.0, 0.0, -9.81))


def synthetic(config, n, seed=0, noise=0.0, orientation=True, lo=0.5, hi=8.0):
    """A recording of ``config``'s equilibria for random tensions (position noise ``noise`` m)."""
    rng = np.random.default_rng(seed)
    T = rng.uniform(lo, hi, (n, config.n_tensions))
    b = ParallelRobot(config).solve_batch(T)
    assert b.converged.all()
    return {
        "stamp": 0.5 * np.arange(1, n + 1),
        "tensions": T,
        "position": b.positions + rng.normal(0.0, noise, b.positions.shape),
        "quaternion": Rotation.from_matrix(b.rotations).as_quat() if orientation else None,
        "dropped": {},
    }


def samples_of(rec):
    return Samples(
        rec["stamp"],
        rec["tensions"],
        rec["position"],
        rec["quaternion"],
        np.zeros(len(rec["stamp"]), int),
        {},
    )


@pytest.fixture
def pcr(monkeypatch, capsys):
    """``pcr`` in-process through pcr_core.cli.main (the calibrate entry point of setup.py added when
    the installed metadata predates it); returns (rc, stdout, stderr)."""
    found = cli_main.command_entry_points()
    if not any(ep.name == "calibrate" for ep in found):
        ep = EntryPoint("calibrate", "pcr_core.cli.calibrate:register", cli_main.ENTRY_POINT_GROUP)
        monkeypatch.setattr(
            cli_main, "command_entry_points", lambda: sorted([*found, ep], key=lambda e: e.name)
        )

    def run(*argv):
        capsys.readouterr()
        rc = cli_main.main([str(a) for a in argv])
        out = capsys.readouterr()
        return rc, out.out, out.err

    return run


# ------------------------------------------------------------------------------ recovery
def test_known_parameters_recovered_exactly_without_noise():
    params = parse_parameters(
        "youngs_modulus,tension_bias[0],tension_bias[4],platform_mass,angle_deg[7]", START
    )
    true = [1.2e6, 0.5, -0.3, 0.05, 4.0]
    truth = apply(START, params, true)
    rec = synthetic(truth, 30, seed=1)
    r = fit(START, params, samples_of(rec), holdout=0.2)
    assert r.not_identifiable == []
    got = [r.values[p.name] for p in params]
    np.testing.assert_allclose(got, true, rtol=1e-6, atol=1e-6)
    assert r.validation_mm[0] > 0.1  # the starting robot is visibly wrong on the held-out samples
    assert r.validation_mm[1] < 1e-5
    assert r.n_fit == 24 and r.n_holdout == 6
    # the fitted robot is the starting one with only these keys changed
    assert values_of(r.config, params) == pytest.approx(got)
    assert apply(START, params, got).fingerprint() == r.config.fingerprint()


def test_sensitivities_match_finite_differences_of_the_full_solve():
    config = dataclasses.replace(START, platform_mass=0.03)
    names = "youngs_modulus[2],tension_bias[1],tension_gain[4],platform_mass,gravity,platform_radius"
    params = parse_parameters(names + ",tendon_offset,angle_deg[2]", config)
    T = np.random.default_rng(2).uniform(0.5, 6.0, (3, config.n_tensions))
    v0 = np.array(values_of(config, params))
    model = PoseModel(config, params, T)
    x, conv = model.solve(v0)
    assert conv.all()
    dp, dr = model.pose_sensitivity(v0, x)
    for j, p in enumerate(params):
        h = 1e-3 * p.scale
        poses = []
        for sign in (1, -1):
            v = v0.copy()
            v[j] += sign * h
            m = PoseModel(config, params, T)
            xs, ok = m.solve(v)
            assert ok.all()
            poses.append(m.poses(v, xs))
        fd_p = (poses[0][0] - poses[1][0]) / (2 * h)
        fd_r = so3_log(poses[0][1] @ np.swapaxes(poses[1][1], 1, 2)) / (2 * h)
        scale = np.abs(fd_p).max()
        assert scale > 0, p.name
        np.testing.assert_allclose(dp[:, :, j], fd_p, atol=1e-5 * scale, err_msg=p.name)
        np.testing.assert_allclose(
            dr[:, :, j], fd_r, atol=1e-5 * max(np.abs(fd_r).max(), 1e-12), err_msg=p.name
        )


# ------------------------------------------------------------------------------ identifiability
def test_platform_radius_from_position_only_without_tilt_is_not_identifiable():
    """Base and platform circles equal: the legs stand straight, a platform radius a little off
    bends them only to second order, below 0.05 mm of noise."""
    start = RobotConfig.from_preset("paper")
    params = parse_parameters("platform_radius", start)
    truth = apply(start, params, [0.102])
    rec = synthetic(truth, 40, seed=3, noise=5e-5, orientation=False)
    R = ParallelRobot(truth).solve_batch(rec["tensions"]).rotations
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0)))
    assert tilt.max() < 1.0  # the recording hardly tilts the platform
    r = fit(start, params, samples_of(rec))
    assert r.not_identifiable == ["platform_radius"]
    assert r.values["platform_radius"] is None and r.std["platform_radius"] is None
    assert r.summary()["parameters"]["platform_radius"] == {"value": None, "std": None}
    # the same recording without noise does determine it: the verdict comes from the data
    exact = fit(start, params, samples_of(synthetic(truth, 40, seed=3, orientation=False)))
    assert exact.values["platform_radius"] == pytest.approx(0.102, abs=1e-8)


def test_stiffness_and_all_tendon_gains_only_as_ratios():
    """Without gravity the statics depend on E and the tendon gains only through gain / E: the exact
    null direction is named and no number is returned for them; the poses are still fitted."""
    config = RobotConfig.from_preset("paper")
    params = parse_parameters("youngs_modulus,tension_gain[*]", config)
    truth = apply(config, params, [1.1e6] + [1.0] * config.n_tensions)
    r = fit(config, params, samples_of(synthetic(truth, 20, seed=4)), holdout=0.0)
    assert set(r.not_identifiable) == {p.name for p in params}
    exact = [d for d in r.weak_directions if d["exact"]]
    assert len(exact) == 1 and len(exact[0]["direction"]) == len(params)
    assert r.fit_rms_mm[1] < 1e-5  # the identified combination (gain / E) fits the poses
    gains = np.array([t.tension_gain for t in r.config.tendon_specs])
    np.testing.assert_allclose(gains / r.config.youngs_modulus, 1.0 / 1.1e6, rtol=1e-6)


def test_platform_mass_without_gravity_has_no_effect():
    config = RobotConfig.from_preset("paper")
    params = parse_parameters("youngs_modulus,platform_mass", config)
    r = fit(config, params, samples_of(synthetic(apply(config, params, [1.1e6, 0.0]), 12, seed=5)))
    assert r.not_identifiable == ["platform_mass"]
    assert r.values["youngs_modulus"] == pytest.approx(1.1e6, rel=1e-7)
    alone = fit(config, params[1:], samples_of(synthetic(config, 6, seed=5)))  # nothing left to fit
    assert alone.not_identifiable == ["platform_mass"] and alone.weak_directions[0]["exact"]


# ------------------------------------------------------------------------------ bad input
def test_recording_files_round_trip_and_bad_files_one_line(tmp_path):
    n = START.n_tensions
    rec = synthetic(START, 5, seed=6)
    for suffix in (".csv", ".npz"):
        path = write_recording(tmp_path / f"rec{suffix}", rec)
        back = load_recording(path, n)
        for k in ("stamp", "tensions", "position", "quaternion"):
            np.testing.assert_allclose(back[k], rec[k], rtol=0, atol=1e-15)
    header = "stamp," + ",".join(f"t{k}" for k in range(n)) + ",x,y,z"
    row = ",".join(["1.0"] + ["1.0"] * n + ["0.0", "0.0", "0.3"])
    cases = {
        "nan.csv": (f"{header}\n{row}\n{row.replace('1.0', '2.0', 1).replace('0.3', 'nan')}\n", "NaN"),
        "missing.csv": (f"{header.replace(',z', '')}\n", "missing columns ['z']"),
        "short.csv": (f"{header}\n1.0,2.0\n", "row 2 has 2 values"),
        "extra.csv": (f"{header},t{n}\n", f"the robot has {n}"),
        "repeat.csv": (f"{header}\n{row}\n{row}\n", "repeated stamps"),
        "empty.csv": ("", "no header"),
        "rec.txt": ("x", "unknown format"),
    }
    for name, (text, msg) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(PCRInputError, match=msg.replace("[", r"\[").replace("]", r"\]")) as e:
            load_recording(tmp_path / name, n)
        assert "\n" not in str(e.value)
    np.savez(tmp_path / "len.npz", stamp=np.arange(3.0), tensions=np.ones((3, n)), position=np.ones((2, 3)))
    with pytest.raises(PCRInputError, match="mismatched lengths"):
        load_recording(tmp_path / "len.npz", n)
    np.savez(tmp_path / "nopos.npz", stamp=np.arange(3.0), tensions=np.ones((3, n)))
    with pytest.raises(PCRInputError, match="missing arrays"):
        load_recording(tmp_path / "nopos.npz", n)
    with pytest.raises(PCRInputError, match="no such file"):
        load_recording(tmp_path / "absent.mcap", n)


@pytest.mark.parametrize(
    "text, msg",
    [
        ("", "at least one"),
        ("stiffness", "not a parameter the calibration fits"),
        ("tension_bias[9]", "index 0..8"),
        ("platform_mass[0]", "no index"),
        ("youngs_modulus,youngs_modulus[1]", "repeats"),
        ("tension_bias[", "write name"),
    ],
)
def test_bad_parameter_lists(text, msg):
    with pytest.raises(PCRInputError, match=msg.replace("[", r"\[")):
        parse_parameters(text, START)


def test_shared_parameter_needs_equal_legs():
    legs = [{"youngs_modulus": 1e6}, {"youngs_modulus": 2e6}, {}]
    config = RobotConfig.from_dict({"preset": "paper", "legs": legs})
    with pytest.raises(PCRInputError, match=r"fit one per leg with youngs_modulus\[\*\]"):
        parse_parameters("youngs_modulus", config)
    assert len(parse_parameters("youngs_modulus[*]", config)) == 3


# ------------------------------------------------------------------------------ command line
def test_cli_fit_end_to_end_on_a_synthetic_csv(tmp_path, pcr):
    robot = tmp_path / "start.yaml"
    robot.write_text("preset: paper\ngravity: [0.0, 0.0, -9.81]\n")
    params = parse_parameters("youngs_modulus,tension_bias[*],platform_mass", START)
    truth = apply(START, params, [0.9e6, 0.2, 0, 0, 0, 0.3, 0, 0, 0, 0, 0.02])
    csv = write_recording(tmp_path / "rec.csv", synthetic(truth, 30, seed=7))
    out = tmp_path / "cal" / "calibrated.yaml"
    rc, stdout, err = pcr(
        "calibrate", "fit", csv, "--robot", robot, "--params", "youngs_modulus,tension_bias[*],platform_mass",
        "--out", out, "--json", "--no-progress",
    )  # fmt: skip
    assert rc == 0, err
    summary = json.loads(stdout)
    assert set(summary) == {"parameters", "not_identifiable", "samples", "validation", "fit_time_s"}
    assert set(summary["samples"]) == {"used", "dropped"} and summary["samples"] == {"used": 30, "dropped": 0}
    assert set(summary["validation"]) == {"before_mm", "after_mm"}
    assert summary["not_identifiable"] == []
    assert summary["parameters"]["youngs_modulus"]["value"] == pytest.approx(0.9e6, rel=1e-6)
    assert summary["parameters"]["tension_bias[4]"]["value"] == pytest.approx(0.3, abs=1e-5)
    assert summary["parameters"]["platform_mass"]["value"] == pytest.approx(0.02, abs=1e-6)
    assert summary["validation"]["after_mm"] < 1e-4 < summary["validation"]["before_mm"]
    # the robot file: comment block, general schema, only the fitted keys changed
    text = out.read_text()
    assert text.startswith("# calibrated by pcr calibrate fit")
    written = RobotConfig.from_file(out)
    assert written.youngs_modulus == pytest.approx(0.9e6, rel=1e-6)
    assert [t.tension_bias for t in written.tendon_specs][4] == pytest.approx(0.3, abs=1e-5)
    start_d, new_d = START.to_dict(), written.to_dict()
    changed = {k for k in new_d if new_d[k] != start_d.get(k)}
    assert changed == {"youngs_modulus", "platform_mass", "legs"}
    assert new_d["legs"][0]["youngs_modulus"] == new_d["youngs_modulus"]
    report = json.loads((tmp_path / "cal" / "calibrated.report.json").read_text())
    assert {"identifiability", "correlation", "fit_rms_mm", "start"} <= set(report)
    for png in ("calibrated_residuals.png", "calibrated_confidence.png"):
        assert (tmp_path / "cal" / png).stat().st_size > 1000


def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path, pcr):
    csv = tmp_path / "rec.csv"
    n = START.n_tensions
    csv.write_text("stamp," + ",".join(f"t{k}" for k in range(n)) + ",x,y\n")
    out = tmp_path / "o" / "cal.yaml"
    cases = [
        (csv, "youngs_modulus", "missing columns"),
        (tmp_path / "none.csv", "youngs_modulus", "no such file"),
        (csv, "young", "not a parameter"),
    ]
    for rec, params, msg in cases:
        rc, _, err = pcr("calibrate", "fit", rec, "--robot", "paper", "--params", params, "--out", out)
        assert rc == 2 and msg in err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    rc, _, err = pcr("calibrate", "fit", csv, "--params", "youngs_modulus", "--out", tmp_path / "cal.txt")
    assert rc == 2 and ".yaml" in err
    rc, _, err = pcr("calibrate", "plan", "--robot", "paper", "--n", "0", "--out", tmp_path / "w.csv")
    assert rc == 2 and "--n must be >= 1" in err
    assert not (tmp_path / "o").exists() and not (tmp_path / "w.csv").exists()


def test_plan_waypoints_file(tmp_path, pcr):
    out = tmp_path / "waypoints.csv"
    rc, stdout, err = pcr(
        "calibrate", "plan", "--robot", "paper", "--n", "6", "--candidates", "40", "--out", out, "--json",
        "--no-progress", "--params", "youngs_modulus,platform_radius",
    )  # fmt: skip
    assert rc == 0, err
    summary = json.loads(stdout)
    assert summary["targets"] == 6 and summary["rows_per_target"] == 25  # 0.5 s at 50 Hz
    rows = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]
    assert rows[0] == "x,y,z" and len(rows) == 1 + 6 * 25
    pts = np.array([[float(c) for c in r.split(",")] for r in rows[1:]])
    targets = pts[::25]
    np.testing.assert_array_equal(np.repeat(targets, 25, axis=0), pts)
    assert len(np.unique(targets, axis=0)) == 6
    # every target is reachable: the inverse of the starting robot puts the platform there
    robot = ParallelRobot.from_preset("paper")
    for p in targets[:2]:
        assert np.max(np.abs(robot.inverse(p).error)) < 1e-6


def test_d_optimal_plan_beats_random_targets():
    params = parse_parameters("youngs_modulus,tension_bias[0],platform_radius", START)
    best = plan(START, params, 8, n_candidates=60, seed=1, orientation=False)
    rows, k = waypoint_rows(best["targets"], 0.1, 50.0)
    assert k == 5 and rows.shape == (40, 3)
    # the greedy choice against the first 8 candidates of the same pool
    from pcr_core.calibration_plan import candidate_targets, inverse_states, scaled_sensitivities

    robot = ParallelRobot(START)
    targets = candidate_targets(robot, 60, np.random.default_rng(1))
    T, X, _ = inverse_states(robot, targets)
    J = scaled_sensitivities(START, params, T[:8], X[:8], None).reshape(-1, len(params))
    assert best["log_det"] > np.linalg.slogdet(J.T @ J)[1]


def test_load_samples_merges_recordings_and_splits_each_by_time(tmp_path):
    a = write_recording(tmp_path / "a.csv", synthetic(START, 10, seed=8))
    rec_b = synthetic(START, 5, seed=9, orientation=False)
    rec_b["dropped"] = {"not settled": 3}
    b = write_recording(tmp_path / "b.npz", rec_b)
    s = load_samples([a, b], START.n_tensions)
    assert len(s) == 15 and s.quaternion is None  # orientation only if every recording has it
    assert s.dropped == {"not settled": 3}
    from pcr_core.calibration import split_by_time

    fit_idx, test_idx = split_by_time(s, 0.2)
    assert len(test_idx) == 3 and set(test_idx) == {8, 9, 14}
    write_waypoints(tmp_path / "w.csv", np.zeros((2, 3)))


@pytest.mark.process
def test_plan_inverse_in_worker_processes_matches_inline():
    from pcr_core.calibration_plan import candidate_targets, inverse_states

    robot = ParallelRobot(START)
    targets = candidate_targets(robot, 12, np.random.default_rng(2))

    T1, X1, k1 = inverse_states(robot, targets)
    T2, X2, k2 = inverse_states(robot, targets, workers=2)
    np.testing.assert_array_equal(k1, k2)
    # chunks restart the warm start: the same least-effort answers to the inverse's tolerance
    np.testing.assert_allclose(T1, T2, atol=1e-6)


def test_robust_loss_rejects_outliers():
    config = RobotConfig.from_preset("paper")
    params = parse_parameters("youngs_modulus", config)
    rec = synthetic(apply(config, params, [1.1e6]), 24, seed=10, noise=1e-5, orientation=False)
    rec["position"][[3, 11, 17]] += [0.004, -0.003, 0.005]  # three gross outliers (mm-sized)
    robust = fit(config, params, samples_of(rec), holdout=0.0, loss="huber")
    assert robust.values["youngs_modulus"] == pytest.approx(1.1e6, rel=5e-3)
    assert robust.residual_scale_mm < 0.02  # the MAD scale: the outliers do not inflate it
    # the plain least squares: the outliers swamp the residual scale, E is not resolved to 1 %
    plain = fit(config, params, samples_of(rec), holdout=0.0, loss="linear")
    assert plain.residual_scale_mm > 0.5 and plain.not_identifiable == ["youngs_modulus"]
