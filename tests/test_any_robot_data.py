"""Section 3 of issue 19 for the example robot files: the one robot-spec resolver, the exact inverse
(position and pose, re-simulated), the reachable workspace and tilt range, the picture of every leg's
tendons, and the ANN end to end (generate -> train -> a model that records its robot and refuses
any other)."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pcr_core.closed_chain import ParallelRobot
from pcr_core.config import ACCURATE_ORDERS, PAPER_ORDERS, PLANT_KEYS, RobotConfig, resolve_robot
from pcr_core.errors import PCRInputError
from pcr_core.inverse import EffortCost
from pcr_core.lie import so3_log

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "config" / "robots"
#: the example files the statics solver takes: all of them (fixed joints and single robots included)
SOLVED = (
    "fixed_joints_3x3",
    "four_leg_two_tendon",
    "helical_3x3",
    "paper",
    "single_four_tendon",
    "six_leg_one_tendon",
    "till_helical",
)


@pytest.fixture(scope="module")
def robots():
    return {name: ParallelRobot.from_file(ROBOTS / f"{name}.yaml") for name in SOLVED}


def _one_line_error(capsys, rc, *words):
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err


# ------------------------------------------------------------------------------------ resolver
def test_solved_examples_are_exactly_the_files_the_solver_takes():
    taken = []
    for path in sorted(ROBOTS.glob("*.yaml")):
        config = RobotConfig.from_file(path)  # every example is a valid file
        try:
            ParallelRobot(config)
        except PCRInputError as exc:  # e.g. fixed joints on legs that cannot move their tips in 6 DOF
            assert "\n" not in str(exc)
            continue
        taken.append(path.stem)
    assert tuple(taken) == SOLVED


def test_one_resolver_for_presets_robot_files_plant_files_and_mappings(tmp_path):
    from pcr_core import plant
    from pcr_core.learning.model import InverseModel

    assert PLANT_KEYS == plant.PLANT_KEYS
    s = resolve_robot("paper")
    assert (s.kind, s.plant, s.text) == ("preset", {}, None)
    assert s.config.fingerprint() == RobotConfig.from_preset("paper").fingerprint()
    # paper.yaml spells out the default robot leg by leg: the accurate preset's orders and fingerprint,
    # the robot the shipped model is trained for
    f = resolve_robot(ROBOTS / "paper.yaml")
    assert f.kind == "robot file" and f.config.orders == ACCURATE_ORDERS and f.plant == {}
    assert f.config.fingerprint() == RobotConfig.from_preset("accurate").fingerprint()
    assert f.config.fingerprint() == InverseModel.load(None).robot_fingerprint
    # a robot file with a preset key keeps that preset's discretisation
    (tmp_path / "paper_preset.yaml").write_text("preset: paper\nname: mine\n")
    g = resolve_robot(tmp_path / "paper_preset.yaml")
    assert g.config.orders == PAPER_ORDERS and g.config.fingerprint() == s.config.fingerprint()
    assert f.text == (ROBOTS / "paper.yaml").read_text()
    rec = f.record()
    assert rec["file_name"] == "paper.yaml" and rec["sha256"] == hashlib.sha256(f.text.encode()).hexdigest()
    # a plant file: the same robot and effects as the plant module reads
    mismatch = ROOT / "config" / "plant_mismatch.yaml"
    p = resolve_robot(mismatch)
    config, kwargs = plant.read_plant_file(mismatch)
    assert p.kind == "plant file" and p.plant == kwargs
    assert p.config.fingerprint() == config.fingerprint()
    # a plant file naming a robot file beside it, with a robot key overridden
    shutil.copy(ROBOTS / "four_leg_two_tendon.yaml", tmp_path / "four.yaml")
    (tmp_path / "plant.yaml").write_text("robot: four.yaml\nstiffness_scale: 1.1\ntension_max: 15\n")
    q = resolve_robot(tmp_path / "plant.yaml")
    assert q.plant == {"stiffness_scale": 1.1} and q.config.n_tensions == 8
    assert q.config.tension_max == 15 and q.config.name == "four_leg_two_tendon"
    # mappings, configurations and robots
    m = resolve_robot({"robot": "paper", "measurement_delay": 0.01})
    assert m.kind == "mapping" and m.plant == {"measurement_delay": 0.01}
    assert resolve_robot({"preset": "paper"}).config.fingerprint() == s.config.fingerprint()
    robot = ParallelRobot.from_preset("paper")
    assert resolve_robot(robot).config.fingerprint() == s.config.fingerprint()
    assert resolve_robot(robot.config).kind == "robot"
    # refusals: one line naming the spec
    (tmp_path / "nested.yaml").write_text("robot: plant.yaml\n")
    for spec, words in (
        ("nonsense", "neither a preset"),
        (tmp_path / "nested.yaml", "itself a plant file"),
        (3, "must be a preset"),
    ):
        with pytest.raises(PCRInputError, match=words) as err:
            resolve_robot(spec, "--robot")
        assert "\n" not in str(err.value)


def test_the_cli_reads_a_plant_file_as_its_robot(capsys):
    from pcr_core.cli.main import main

    mismatch = ROOT / "config" / "plant_mismatch.yaml"
    assert main(["describe", "--robot", str(mismatch), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fingerprint"] == resolve_robot(mismatch).config.fingerprint()


# ------------------------------------------------------------------------------------- inverse
@pytest.mark.parametrize("name", SOLVED)
def test_exact_inverse_of_each_example_robot(robots, name):
    """A target made by the forward statics from tensions in [1, 6] N: the inverse reaches it within
    the bounds (re-simulated <= 1e-6 m) with no more effort than those tensions; with >= 6 tensions
    also the pose (square robots: the tensions themselves), else a clear refusal."""
    robot = robots[name]
    T = np.random.default_rng(3).uniform(1.0, 6.0, robot.n_tensions)
    eq = robot.solve(T)
    assert eq.converged
    res = robot.inverse(eq.position)
    lo, hi = robot.tension_bounds
    assert res.converged and res.reachable and res.tensions.shape == (robot.n_tensions,)
    assert np.all(res.tensions >= lo) and np.all(res.tensions <= hi)
    assert np.linalg.norm(robot.solve(res.tensions).position - eq.position) <= 1e-6
    assert res.cost <= EffortCost().sized(robot.n_tensions)(T, float(so3_log(eq.rotation)[2])) + 1e-9
    # a nearby target the forward statics reach (a single robot's reachable set can be a thin shell)
    near = robot.solve(T + np.linspace(-0.3, 0.3, robot.n_tensions), guess=eq).position
    track = robot.inverse(near, guess=res)
    assert track.reachable and np.linalg.norm(robot.solve(track.tensions).position - track.target) <= 1e-6
    if robot.n_tensions < 6:
        with pytest.raises(PCRInputError, match="position targets"):
            robot.inverse(eq.position, orientation=eq.rotation)
        return
    pose = robot.inverse(eq.position, orientation=eq.rotation)
    assert pose.converged and pose.reachable
    again = robot.solve(pose.tensions)
    assert np.linalg.norm(again.position - eq.position) <= 1e-6
    assert np.linalg.norm(so3_log(again.rotation @ eq.rotation.T)) * robot.leg_length <= 1e-6
    if robot.n_tensions == 6:  # square for a pose: the inverse gives back the tensions
        np.testing.assert_allclose(pose.tensions, T, atol=1e-6)


def test_under_actuated_robots_say_which_targets_they_take():
    legs = [{"tendons": [{"angle_deg": 90}]} for _ in range(4)]
    four = ParallelRobot(RobotConfig.from_dict({"preset": "paper", "legs": legs}))
    eq = four.solve(np.full(4, 2.0))
    words = r"4 tensions, too few for a pose .*position targets \(3 DOF\) only"
    with pytest.raises(PCRInputError, match=words):
        four.inverse(eq.position, orientation=np.eye(3))
    res = four.inverse(eq.position + np.array([0.0, 0.0, -5e-4]))
    assert res.reachable and np.linalg.norm(four.solve(res.tensions).position - res.target) <= 1e-6
    legs = [{"tendons": [{"angle_deg": 90}]}, {"tendons": [{"angle_deg": 90}]}, {"tendons": []}]
    two = ParallelRobot(RobotConfig.from_dict({"preset": "paper", "legs": legs}))
    with pytest.raises(PCRInputError, match="2 tensions, too few for a position.*no inverse target"):
        two.inverse(two.solve([1.0, 1.0]).position)


# ----------------------------------------------------------------------------------- workspace
def test_workspace_of_a_four_leg_robot_holds_its_equilibria_and_the_inverse_reaches_inside(robots):
    from pcr_core.workspace import DEFAULT_MIN_TENSION, compute_workspace, tension_box

    robot = robots["four_leg_two_tendon"]
    ws = compute_workspace(robot, n_directions=60, n_random=300, seed=1)
    assert ws.tensions.shape[1] == 8 and ws.fingerprint == robot.fingerprint() and ws.volume > 0
    lo, hi = tension_box(robot, DEFAULT_MIN_TENSION)
    T = lo + (hi - lo) * np.random.default_rng(7).random((40, 8))
    batch = robot.solve_batch(T)
    assert batch.converged.all()
    assert ws.contains(batch.positions, margin=5e-4).all()
    for p in ws.sample(3, np.random.default_rng(2), margin=-1e-3):
        res = robot.inverse(p)
        assert res.reachable and np.linalg.norm(robot.solve(res.tensions).position - p) <= 1e-6


@pytest.mark.parametrize("name", ["six_leg_one_tendon", "fixed_joints_3x3"])
def test_pcr_workspace_and_tilt_range_of_a_non_paper_robot(tmp_path, capsys, name):
    """The tilt over the workspace (every robot) and at a held position (--orientation): the
    clamped-leg robot tilts as it moves but, at a held position, only within the inverse's tolerance
    (its orientation follows its position; off-centre its reference is its least-effort tilt)."""
    from pcr_core.cli.main import main

    args = ["workspace", "--robot", str(ROBOTS / f"{name}.yaml"), "--out", str(tmp_path / "ws")]
    args += ["--n-directions", "40", "--n-random", "100", "--orientation", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["volume_mm3"] > 0 and out["fingerprint"] == ParallelRobot.from_file(args[2]).fingerprint()
    for axis in ("about_x_deg", "about_y_deg"):
        lo, hi = out["tilt_over_workspace"][axis]
        assert -30 < lo < -0.3 and 0.3 < hi < 30, out["tilt_over_workspace"]
    rows = [r for r in out["tilt_range"] if r["position_m"][2] < out["max_mm"][2] * 1e-3 - 1e-4]
    assert rows and all("min_deg" in r and r["min_deg"] <= 0 <= r["max_deg"] for r in rows)
    if name == "fixed_joints_3x3":
        assert all(r["max_deg"] - r["min_deg"] < 0.01 for r in rows), rows
        assert {r["reference"] for r in rows} == {"level", "least_effort"}, rows
    else:
        assert all(r["level_reachable"] and r["min_deg"] < 0 < r["max_deg"] for r in rows)
    written = {p.name for p in (tmp_path / "ws").iterdir()}
    assert written >= {"workspace.npz", "workspace.png", "tilt_range.json"}


def test_tilt_range_of_an_under_actuated_robot_is_refused_before_any_work(tmp_path, capsys):
    import yaml

    from pcr_core.cli.main import main

    legs = [{"tendons": [{"angle_deg": 90}]} for _ in range(4)]
    path = tmp_path / "four_one.yaml"
    path.write_text(yaml.safe_dump({"preset": "paper", "legs": legs}))
    rc = main(["workspace", "--robot", str(path), "--out", str(tmp_path / "ws"), "--orientation"])
    _one_line_error(capsys, rc, "4 tensions", "position targets (3 DOF) only")
    assert not (tmp_path / "ws").exists()


# -------------------------------------------------------------------------------------- render
def test_the_picture_draws_every_legs_tendons_on_their_paths(robots):
    from pcr_core.render import default_tensions, geometry

    for name in ("four_leg_two_tendon", "helical_3x3"):
        robot = robots[name]
        eq = robot.solve(default_tensions(robot))
        geo = geometry(robot, eq, n_points=41)
        legs = robot.config.leg_specs()
        assert [t.shape[0] for t in geo.tendons] == list(robot.tendons_per_leg)
        tips = [g[-1, :3, 3] for g in geo.frames]
        np.testing.assert_allclose(tips, robot.backbones(eq, 41)[:, -1], atol=1e-12)
        for leg, frames, tendons in zip(legs, geo.frames, geo.tendons):
            for spec, path in zip(leg.tendons, tendons):
                for end, rho, turn in ((0, spec.offset, 0.0), (-1, spec.tip_offset, spec.helix_turns)):
                    d = frames[end, :3, :3].T @ (path[end] - frames[end, :3, 3])  # body frame
                    psi = np.deg2rad(spec.angle_deg) + 2 * np.pi * turn
                    np.testing.assert_allclose(d, rho * np.array([np.cos(psi), np.sin(psi), 0.0]), atol=1e-12)
    # the paper robot's default tensions are the ones pcr render always used
    assert default_tensions(robots["paper"]).tolist() == [6, 0, 0, 0, 2, 0, 0, 0, 2]


def test_pcr_render_draws_every_example_robot(tmp_path, capsys):
    from pcr_core.cli.main import main

    for path in sorted(ROBOTS.glob("*.yaml")):
        out = tmp_path / f"{path.stem}.png"
        assert main(["render", "--robot", str(path), "--out", str(out), "--json"]) == 0
        info = json.loads(capsys.readouterr().out)
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert info["loaded"] is (path.stem in SOLVED)
    # a valid file the solver refuses (fixed joints on the paper's three-mode legs) is drawn unloaded
    refused = tmp_path / "fixed_paper.yaml"
    refused.write_text("preset: paper\nplatform_joint: fixed\n")
    assert main(["render", "--robot", str(refused), "--out", str(tmp_path / "r.png"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["loaded"] is False
    rc = main(["render", "--robot", str(refused), "--tensions", ",".join(["1"] * 9)])
    _one_line_error(capsys, rc, "--tensions", "draws it unloaded")


# ------------------------------------------------------------------------------------------ ANN
def test_ann_for_a_four_leg_robot_end_to_end(tmp_path, capsys):
    """pcr generate / train / evaluate / bench ann --robot FILE: 8 outputs, the robot (fingerprint and
    file) recorded in the model, and a model for another robot refused in one line (exit 2)."""
    pytest.importorskip("torch")
    from pcr_core.cli.main import main
    from pcr_core.learning.model import InverseModel

    robot_file = ROBOTS / "four_leg_two_tendon.yaml"
    robot = ParallelRobot.from_file(robot_file)
    data, model_dir = tmp_path / "data", tmp_path / "model"
    gen = ["generate", "--robot", str(robot_file), "--n", "120", "--chunk-size", "60", "--workers", "1"]
    assert main([*gen, "--out", str(data), "--no-progress", "--json"]) == 0
    capsys.readouterr()
    train = ["train", str(data), "--out", str(model_dir), "--epochs", "4", "--no-progress", "--json"]
    rc = main([*train, "--robot", "paper"])
    _one_line_error(capsys, rc, "generated for robot 'four_leg_two_tendon'", "pcr generate --robot paper")
    assert not model_dir.exists()
    assert main([*train, "--robot", str(robot_file)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_outputs"] == 8 and out["architecture"].endswith("-> 8 linear")
    model = InverseModel.load(out["model"])
    assert model.architecture.n_outputs == robot.n_tensions == 8
    rec = model.metadata["robot"]
    assert model.robot_fingerprint == rec["fingerprint"] == robot.fingerprint()
    assert rec["source"]["text"] == robot_file.read_text() and rec["source"]["file_name"] == robot_file.name
    assert rec["describe"]["tension_order"] == list(robot.tension_names)
    assert RobotConfig.from_dict(rec["config"]).fingerprint() == robot.fingerprint()
    assert model.make_robot().fingerprint() == robot.fingerprint()
    centre = 0.5 * (model.domain.lo + model.domain.hi)
    assert model.predict(centre).shape == (8,)
    # the model's own robot is taken; another robot is refused before anything is written
    ev = ["evaluate", "--model", str(model_dir), "--fresh", "8", "--timing-samples", "3", "--batch", "20"]
    ev += ["--no-plots", "--no-progress", "--json"]
    assert main([*ev, "--robot", str(robot_file), "--out", str(tmp_path / "ev")]) == 0
    report = json.loads(capsys.readouterr().out)["model"]
    assert report["robot_fingerprint"] == robot.fingerprint() and report["layer_sizes"][-1] == 8
    assert report["paper_robot"] is False  # the paper's figures are not set beside this robot's
    rc = main([*ev, "--robot", "paper", "--out", str(tmp_path / "ev_paper")])
    _one_line_error(capsys, rc, "four_leg_two_tendon.yaml", "8 tensions", "'paper', 9 tensions", "pcr train")
    assert not (tmp_path / "ev_paper").exists()
    target = ",".join(f"{v:.6f}" for v in centre)
    helical = str(ROBOTS / "helical_3x3.yaml")
    rc = main(["inverse", "--model", str(model_dir), "--robot", helical, "--target", target])
    _one_line_error(capsys, rc, "was trained for robot 'four_leg_two_tendon'", "helical_3x3")
    assert main(["inverse", "--model", str(model_dir), "--target", target, "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["tensions_n"]) == 8
    # pcr bench ann: the warm physics baseline is the model's robot; --robot must be that robot
    bench = [
        "bench",
        "ann",
        "--model",
        str(model_dir),
        "--single",
        "300",
        "--batch",
        "2000",
        "--physics",
        "3",
    ]
    assert main([*bench, "--robot", str(robot_file), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["robot"] == {
        "name": "four_leg_two_tendon",
        "fingerprint": robot.fingerprint(),
        "n_tensions": 8,
    }
    assert res["warm_physics"]["n_solves"] == 3 and res["warm_physics"]["median_s"] > 0
    assert res["single_query"]["median_us"] > 0 and res["batch"]["queries_per_s"] > 0
    assert main(bench) == 0  # default: the model's robot, named in the table
    assert "warm physics solve, robot four_leg_two_tendon" in capsys.readouterr().out
    for other, words in ((helical, "helical_3x3"), ("paper", "'paper', 9 tensions")):
        rc = main([*bench, "--robot", other, "--json"])
        _one_line_error(capsys, rc, "was trained for robot 'four_leg_two_tendon'", words)
    # the shipped model is for the paper's robot: refused for this one
    rc = main(["inverse", "--robot", str(robot_file), "--target", "0,0,0.298"])
    _one_line_error(capsys, rc, "9 tensions", "'four_leg_two_tendon', 8 tensions")
    # a dataset of another robot is not this model's test split
    other = tmp_path / "paper_data"
    gen_paper = ["generate", "--robot", "paper", "--n", "12", "--workers", "1", "--no-progress"]
    assert main([*gen_paper, "--out", str(other)]) == 0
    capsys.readouterr()
    rc = main([*ev, "--data", str(other), "--out", str(tmp_path / "ev_other")])
    _one_line_error(capsys, rc, "--data", "generated for robot 'paper'")


@pytest.mark.parametrize("name", SOLVED)
def test_pcr_solve_and_inverse_take_each_example_robot(robots, name, capsys):
    from pcr_core.cli.main import main

    robot, path = robots[name], str(ROBOTS / f"{name}.yaml")
    T = np.random.default_rng(5).uniform(1.0, 6.0, robot.n_tensions)
    assert main(["solve", "--robot", path, "--tensions", ",".join(f"{t:.6f}" for t in T), "--json"]) == 0
    solved = json.loads(capsys.readouterr().out)
    assert {"position_m", "rotation", "converged", "tensions_n"} <= set(solved) and solved["converged"]
    target = ",".join(f"{v:.9f}" for v in solved["position_m"])
    assert main(["inverse", "--mode", "physics", "--robot", path, "--target", target, "--json"]) == 0
    inv = json.loads(capsys.readouterr().out)
    assert {"position_m", "rotation", "converged", "tensions_n", "reachable"} <= set(inv)
    assert inv["reachable"] and inv["converged"] and len(inv["tensions_n"]) == robot.n_tensions
    again = robot.solve(inv["tensions_n"]).position
    assert np.linalg.norm(again - np.array(inv["target_m"])) <= 1e-6


def test_every_example_robot_is_within_a_hundredth_of_a_millimetre_of_its_converged_statics():
    """docs/model.md's conclusion on a subset of its studies (scripts/convergence_routed.py's tension
    vectors: 4 random plus the extremes): against the order-6, 10-Gauss reference, each example file
    the solver takes is within 0.01 mm with the orders it ships; the routed ones need order 2 for it
    (order 1, the accurate preset, is not enough for the helical robot)."""
    import dataclasses
    import importlib.util

    script = ROOT / "scripts" / "convergence_routed.py"
    spec = importlib.util.spec_from_file_location("convergence_routed", script)
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    # Till's steel rod under gravity is not converged at the order-6 reference; its convergence is
    # studied against his program (docs/robots.md) and tested to 1e-6 L (tests/test_single_robot.py)
    not_here = {"till_helical"}
    studied = {name: ROBOTS / f"{name}.yaml" for name in SOLVED if name not in not_here}
    assert set(study.ROBOTS) <= set(studied) and set(SOLVED) - set(studied) == not_here
    worst = {}
    for name, path in studied.items():
        shipped = RobotConfig.from_file(path)

        def robot(order, n_gauss, base=shipped):
            return ParallelRobot(dataclasses.replace(base, orders=study._all(order), n_gauss=n_gauss))

        ref = robot(6, 10)
        T = study.tensions(ref, 4, 0)
        p_ref = ref.solve_batch(T).positions
        candidates = {"file": ParallelRobot(shipped)}
        if name in ("helical_3x3", "four_leg_two_tendon"):
            candidates[1] = robot(1, 5)
        for key, r in candidates.items():
            worst[name, key] = np.linalg.norm(r.solve_batch(T).positions - p_ref, axis=1).max()
    assert all(worst[name, "file"] <= 1e-5 for name in studied), worst
    for name in ("helical_3x3", "four_leg_two_tendon"):
        assert RobotConfig.from_file(ROBOTS / f"{name}.yaml").orders == study._all(2)
    assert worst["helical_3x3", 1] > 1e-5, worst
