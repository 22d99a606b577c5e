"""Physics-consistent inverse statics and the reachable workspace (real solver, no mocks)."""

import numpy as np
import pytest
from scipy.optimize import minimize

from pcr_core import ParallelRobot, PCRInputError
from pcr_core.inverse import EffortCost
from pcr_core.lie import so3_log
from pcr_core.workspace import (
    ReachableWorkspace,
    compute_workspace,
    default_workspace_path,
    load_default_workspace,
)


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_preset("accurate")


@pytest.fixture(scope="module")
def samples(robot):
    """Reachable targets: equilibria of random tensions above the pretension floor."""
    rng = np.random.default_rng(11)
    T = rng.uniform(0.5, 20.0, (6, 9))
    batch = robot.solve_batch(T)
    assert batch.converged.all()
    return T, batch.positions


@pytest.fixture(scope="module")
def small_workspace(robot):
    return compute_workspace(robot, n_directions=60, n_random=300, seed=1)


def in_bounds(robot, T):
    lo, hi = robot.tension_bounds
    return np.all(np.isfinite(T)) and np.all(T >= lo - 1e-12) and np.all(T <= hi + 1e-12)


def test_reachable_targets_are_met_exactly(robot, samples):
    _, targets = samples
    for p in targets:
        res = robot.inverse(p)
        assert res.reachable and res.converged
        assert res.error < 1e-8
        assert in_bounds(robot, res.tensions)
        assert np.all(res.tensions >= 0.5 - 1e-12)  # pretension floor
        # re-simulate from scratch: the tensions really put the platform on the target
        check = robot.solve(res.tensions)
        assert np.linalg.norm(check.position - p) < 1e-8


def test_effort_is_minimised_kkt(robot, samples):
    """Stationarity of the Lagrangian with sign-correct bound multipliers."""
    _, targets = samples
    res = robot.inverse(targets[0])
    dp, drot = robot.sensitivity(res.equilibrium)
    cost = EffortCost()
    twist = so3_log(res.rotation)[2]
    grad = cost.weights * (res.tensions - 0.5) + cost.twist_weight * twist * drot[2]
    free = ~(res.active_lower | res.active_upper)
    # on the free tensions the cost gradient lies in the row space of dp/dT
    nu, *_ = np.linalg.lstsq(dp[:, free].T, grad[free], rcond=None)
    assert np.linalg.norm(dp[:, free].T @ nu - grad[free]) < 1e-6 * max(1.0, np.linalg.norm(grad))
    mu = grad - dp.T @ nu  # bound multipliers
    assert np.all(mu[res.active_lower] >= -1e-6)  # lower bounds push up
    assert np.all(mu[res.active_upper] <= 1e-6)


def test_cost_no_worse_than_general_optimiser(robot, samples):
    """SLSQP on the same problem (forward solves inside) finds no cheaper feasible tensions."""
    T_data, targets = samples
    p_star = targets[1]
    res = robot.inverse(p_star)
    cost = EffortCost()

    def constraint(T):
        return (robot.solve(np.clip(T, 0.0, 20.0)).position - p_star) * 1e3

    def objective(T):
        eq = robot.solve(np.clip(T, 0.0, 20.0))
        return cost(T, so3_log(eq.rotation)[2])

    opt = minimize(
        objective,
        T_data[1],
        method="SLSQP",
        bounds=[(0.5, 20.0)] * 9,
        constraints=[{"type": "eq", "fun": constraint}],
        options={"ftol": 1e-10, "maxiter": 200},
    )
    assert opt.success
    assert np.linalg.norm(constraint(opt.x)) < 1e-3  # SLSQP met the target to 1 um
    assert res.cost <= opt.fun * (1 + 1e-6) + 1e-9
    assert res.cost < objective(T_data[1])  # and beats the sampled tensions


def test_pure_effort_twists_and_is_cheaper(robot, samples):
    """Without the twist penalty the least-effort solution twists the platform (two mirror minima;
    the symmetric solution is a saddle) and costs less effort than the untwisted one."""
    _, targets = samples
    flat = robot.inverse(targets[1])
    pure = robot.inverse(targets[1], cost=EffortCost(twist_weight=0.0))
    assert flat.reachable and pure.reachable
    assert abs(so3_log(flat.rotation)[2]) < abs(so3_log(pure.rotation)[2])
    assert EffortCost(twist_weight=0.0)(pure.tensions) < EffortCost(twist_weight=0.0)(flat.tensions)


def test_tracking_warm_start_equals_cold(robot, samples):
    _, targets = samples
    prev = robot.inverse(targets[2])
    for k in range(1, 6):
        p = targets[2] + 1e-3 * np.array([np.cos(k), np.sin(k), 0.0]) * 0.5
        prev = robot.inverse(p, guess=prev)
        assert prev.reachable
    cold = robot.inverse(prev.target)
    assert cold.reachable and np.linalg.norm(cold.position - prev.position) < 1e-9
    assert np.abs(cold.tensions - prev.tensions).max() < 1e-6


def test_ann_style_guess(robot, samples):
    T_data, targets = samples
    res = robot.inverse(targets[3], guess=T_data[3] + 0.3)
    assert res.reachable and res.error < 1e-8


def test_unreachable_targets_flagged_with_closest_point(robot, small_workspace):
    c = small_workspace.points.mean(axis=0)
    for target in (
        c + np.array([0.06, 0.0, 0.0]),
        c + np.array([0.0, 0.0, 0.02]),
        np.array([5.0, -3.0, 100.0]),
    ):
        res = robot.inverse(target)
        assert not res.reachable
        assert in_bounds(robot, res.tensions)
        assert np.isclose(res.error, np.linalg.norm(res.position - target))
        # no sampled reachable position is closer to the target than the returned one
        d_samples = np.linalg.norm(small_workspace.points - target, axis=1).min()
        assert res.error <= d_samples + 1e-6
        # and the returned point is an equilibrium of the returned tensions
        assert np.linalg.norm(robot.solve(res.tensions).position - res.position) < 1e-9


def test_orientation_target(robot, samples):
    T_data, _ = samples
    eq = robot.solve(T_data[4])
    res = robot.inverse(eq.position, orientation=eq.rotation)
    assert res.reachable
    assert res.error < 1e-8 and res.rotation_error < 1e-7


@pytest.mark.parametrize("bad", [[np.nan, 0, 0.3], [0, np.inf, 0.3], [0, 0.3], [[0, 0, 0.3]] * 2, "abc"])
def test_bad_targets_raise(robot, bad):
    with pytest.raises(PCRInputError):
        robot.inverse(bad)


def test_bad_options_raise(robot):
    with pytest.raises(PCRInputError):
        robot.inverse([0, 0, 0.298], orientation=np.ones((3, 3)))
    with pytest.raises(PCRInputError):
        EffortCost(pretension=-1.0)
    with pytest.raises(PCRInputError):
        robot.inverse([0, 0, 0.298], guess=[1.0] * 8)


def test_workspace_contains_its_samples_and_round_trips(robot, small_workspace, tmp_path):
    ws = small_workspace
    assert ws.contains(ws.points, margin=1e-9).all()
    assert ws.volume > 0
    lo, hi = ws.bounds
    assert np.all(lo < hi)
    path = ws.save(tmp_path / "ws.npz")
    back = ReachableWorkspace.load(path, robot)
    assert np.isclose(back.volume, ws.volume)
    assert not back.contains(hi + 0.01)


def test_workspace_file_errors(robot, small_workspace, tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a workspace")
    with pytest.raises(PCRInputError):
        ReachableWorkspace.load(bad)
    path = small_workspace.save(tmp_path / "ws.npz")
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(path.read_bytes()[:100])
    with pytest.raises(PCRInputError):
        ReachableWorkspace.load(trunc)
    other = ParallelRobot.from_preset("paper")
    with pytest.raises(PCRInputError, match="another robot"):
        ReachableWorkspace.load(path, other)


def test_shipped_workspace_matches_default_robot(robot, samples):
    assert default_workspace_path().exists()
    ws = load_default_workspace(robot)
    assert ws is not None
    _, targets = samples
    assert ws.contains(targets).all()  # equilibria of in-box tensions lie inside


def _quaternion(R):
    """(x, y, z, w) of a rotation matrix (scipy, an independent implementation)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()


def test_orientation_as_quaternion_equals_matrix(robot, samples):
    T_data, _ = samples
    eq = robot.solve(T_data[4])
    by_matrix = robot.inverse(eq.position, orientation=eq.rotation)
    q = 3.7 * _quaternion(eq.rotation)  # not normalised: normalised by inverse
    by_quat = robot.inverse(eq.position, orientation=q)
    assert by_matrix.reachable and by_quat.reachable and not by_quat.timed_out
    assert np.abs(by_quat.tensions - by_matrix.tensions).max() < 1e-9
    assert by_quat.rotation_error < 1e-7


@pytest.mark.parametrize(
    "bad",
    [
        [0.0, 0.0, 0.0, 0.0],
        [np.nan, 0, 0, 1],
        [0, 0, np.inf, 1],
        [0, 0, 1],
        np.eye(3) * 2.0,
        np.diag([1.0, 1.0, -1.0]),
        "abc",
    ],
)
def test_bad_orientations_refused(robot, bad):
    with pytest.raises(PCRInputError):
        robot.inverse([0, 0, 0.298], orientation=bad)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, "soon"])
def test_bad_time_budget_refused(robot, bad):
    with pytest.raises(PCRInputError):
        robot.inverse([0, 0, 0.298], max_time=bad)


def test_time_budget_returns_best_so_far(robot, samples):
    """A budget far below one SQP iteration: the iterate so far, flagged, within the bounds and
    an equilibrium of its tensions; a generous budget changes nothing."""
    _, targets = samples
    free = robot.inverse(targets[5])
    assert free.reachable and not free.timed_out
    short = robot.inverse(targets[5], max_time=1e-9)
    assert short.timed_out and not short.reachable
    assert in_bounds(robot, short.tensions)
    assert np.linalg.norm(robot.solve(short.tensions).position - short.position) < 1e-9
    assert short.to_dict()["timed_out"] is True
    roomy = robot.inverse(targets[5], max_time=60.0)
    assert roomy.reachable and not roomy.timed_out
    assert np.abs(roomy.tensions - free.tensions).max() < 1e-12


def test_tracking_kkt_newton_equals_cold_sqp(robot, samples):
    """Warm tracking queries (the KKT-Newton path, no inner forward solves) reach the same optimum
    as cold SQP queries: tensions within 1e-6 N, the target met, the equilibrium converged."""
    from pcr_core import inverse as inv

    _, targets = samples
    centre = targets[0]
    th = np.linspace(0.0, 2.0 * np.pi, 9)[1:]
    path = centre + 1.5e-3 * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)
    prev = robot.inverse(centre)
    lo, hi = robot.tension_bounds
    prob = inv._Problem(path[0], None, EffortCost(), np.maximum(lo, 0.5), hi, 1e-9)
    # the compiled iteration (previous active set, KKT solve) runs and equals the quadprog iteration
    fast = inv._track_answer(
        robot, prob.p_star, None, prob.cost, inv._bounds(robot, prob.cost), prob.tol, 1e-6, prev, 0.0
    )
    slow = inv._track_qp(robot, prob, prev, prev.tensions.copy(), 6)
    assert fast is not None and slow is not None
    assert np.abs(fast.tensions - slow.T).max() < 1e-9 and fast.iterations == slow.iterations
    for p in path:
        prev = robot.inverse(p, guess=prev)
        cold = robot.inverse(p)
        assert prev.reachable and prev.converged and prev.error < 1e-8
        assert np.abs(prev.tensions - cold.tensions).max() < 1e-6
        assert np.linalg.norm(robot.solve(prev.tensions).position - p) < 1e-8


def test_tracking_into_unreachable_target_flagged(robot, small_workspace, samples):
    """A tracking query out of reach leaves the fast path and ends as the cold query does."""
    _, targets = samples
    prev = robot.inverse(targets[0])
    far = targets[0] + np.array([0.08, 0.0, 0.0])
    warm, cold = robot.inverse(far, guess=prev), robot.inverse(far)
    assert not warm.reachable and not cold.reachable
    assert in_bounds(robot, warm.tensions)
    assert abs(warm.error - cold.error) < 1e-6


def _pose_samples(robot, n, seed):
    """Reachable poses: equilibria of random tensions above the pretension floor."""
    T = np.random.default_rng(seed).uniform(0.5, 20.0, (n, 9))
    batch = robot.solve_batch(T)
    assert batch.converged.all()
    return batch.positions, batch.rotations


def test_reachable_poses_are_met_exactly(robot):
    """Pose targets (position + rotation): exact when reachable (1e-6 mm, 1e-6 rad), bounds kept,
    and the tensions re-simulated from scratch land on the pose."""
    P, R = _pose_samples(robot, 4, 21)
    for p, Rt in zip(P, R):
        res = robot.inverse(p, orientation=_quaternion(Rt))
        assert res.reachable and res.converged and not res.timed_out
        assert res.error <= 1e-9 and res.rotation_error <= 1e-6
        assert in_bounds(robot, res.tensions) and np.all(res.tensions >= 0.5 - 1e-12)
        check = robot.solve(res.tensions)
        assert np.linalg.norm(check.position - p) <= 1e-9
        assert np.linalg.norm(so3_log(Rt.T @ check.rotation)) <= 1e-6


def test_unreachable_pose_flagged_with_closest_pose(robot, samples):
    """A reachable position with an unreachable tilt: flagged, bounds kept, and the returned pose
    no farther (in |dp|^2 + (L angle)^2) than the nearest pose among sampled equilibria."""
    from pcr_core.workspace import axis_rotation

    _, targets = samples
    p, Rt = targets[0], axis_rotation("x", np.radians(8.0))
    res = robot.inverse(p, orientation=Rt)
    assert not res.reachable and in_bounds(robot, res.tensions)
    L = robot.leg_length
    dist = np.hypot(res.error, L * res.rotation_error)
    Ps, Rs = _pose_samples(robot, 200, 5)
    d_samples = np.hypot(
        np.linalg.norm(Ps - p, axis=1), L * np.linalg.norm(so3_log(np.swapaxes(Rs, 1, 2) @ Rt), axis=1)
    )
    assert dist <= d_samples.min() + 1e-6
    assert np.linalg.norm(robot.solve(res.tensions).position - res.position) < 1e-9


def test_tilt_range_boundaries_are_reachable_and_beyond_not(robot, small_workspace):
    from pcr_core.workspace import axis_rotation, default_tilt_positions, tilt_range

    P = default_tilt_positions(robot, small_workspace)[1:2]
    rows = tilt_range(robot, P, step_deg=0.5, tol_deg=0.05)
    assert [r["axis"] for r in rows] == ["x", "y"]
    for r in rows:
        assert r["level_reachable"] and r["min_deg"] < 0.0 < r["max_deg"]
        for edge in (r["min_deg"], r["max_deg"]):
            inside = robot.inverse(P[0], orientation=axis_rotation(r["axis"], np.radians(edge)))
            beyond = robot.inverse(
                P[0], orientation=axis_rotation(r["axis"], np.radians(edge + np.sign(edge) * 0.1))
            )
            assert inside.reachable and not beyond.reachable


def test_workspace_cli_orientation_writes_tilt_range(tmp_path, capsys):
    """`pcr workspace --orientation`: the tilt table in the JSON summary, its file and its plot."""
    import json

    from pcr_core.cli.main import main

    out = tmp_path / "ws"
    assert (
        main(
            [
                "workspace",
                "--n-directions",
                "40",
                "--n-random",
                "200",
                "--out",
                str(out),
                "--orientation",
                "--json",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    rows = summary["tilt_range"]
    assert {r["axis"] for r in rows} == {"x", "y"} and len(rows) == 6
    assert all(r["level_reachable"] and r["min_deg"] <= 0.0 <= r["max_deg"] for r in rows)
    assert any(r["max_deg"] > 0.5 for r in rows)  # below the rest height it tilts
    assert json.loads((out / "tilt_range.json").read_text()) == rows
    assert (out / "tilt_range.png").stat().st_size > 1000


def test_repeated_tracking_target_returns_the_same_tensions(robot, samples):
    """A tracking query for an unchanged target converges at once and returns the previous
    tensions bit for bit (a controller re-sending its setpoint gets a constant command)."""
    _, targets = samples
    prev = robot.inverse(targets[2])
    prev = robot.inverse(targets[2] + np.array([3e-4, 0.0, 0.0]), guess=prev)
    again = robot.inverse(prev.target, guess=prev)
    assert again.reachable and again.iterations == 0
    assert np.array_equal(again.tensions, prev.tensions)
    # the carried derivatives are the start's (the kernel writes none when it does not move)
    assert np.array_equal(again.equilibrium.jacobian, prev.equilibrium.jacobian)
    assert np.array_equal(again.equilibrium.tension_jacobian, prev.equilibrium.tension_jacobian)


def test_fine_tracking_steps_end_without_derivatives(robot, samples):
    """A 1 kHz loop's steps (12.6 um along a 10 mm circle): the last correction of each query is
    evaluated without derivatives (pcr_core.inverse_tracking.FINAL_TENSION_STEP). The answers equal a cold
    SQP's to 1e-6 N, and the carried dx/dT and Jacobians are those of the last step's start: not
    the answer's own, but within 1e-6 of them (relative)."""
    _, targets = samples
    c = targets[0]
    th = np.arange(1, 26) * 12.6e-6 / 0.01
    path = c + 0.01 * np.stack([np.cos(th) - 1.0, np.sin(th), np.zeros_like(th)], axis=-1)
    prev = robot.inverse(c)
    for p in path:
        prev = robot.inverse(p, guess=prev)
        assert prev.reachable and prev.converged and prev.error < 1e-8
    assert np.abs(prev.tensions - robot.inverse(path[-1]).tensions).max() < 1e-6
    _, jac, dT = robot.residual(prev.equilibrium.state[None], prev.tensions[None])
    exact = robot.state_sensitivity(jac[0], dT[0])
    rel_x = np.abs(prev.sensitivity - exact).max() / np.abs(exact).max()
    rel_j = np.abs(prev.equilibrium.jacobian - jac[0]).max() / np.abs(jac[0]).max()
    assert 1e-13 < rel_x < 1e-6 and 1e-13 < rel_j < 1e-6


def test_workspace_precheck_skips_only_decided_targets(robot, small_workspace):
    """The physics modes' hull pre-check skips the evaluation near the last evaluated point (the
    signed distance is 1-Lipschitz: unit facet normals); along a path that leaves the hull in 0.2 mm
    steps, every target is refused exactly when its own signed distance exceeds the slack."""
    from pcr_core.inverse_modes import WORKSPACE_SLACK_M, InverseSolver, Unreachable

    ws = small_workspace
    assert np.allclose(np.linalg.norm(ws._normals, axis=1), 1.0)
    solver = InverseSolver("physics", robot=robot, workspace=ws)
    c = ws.points.mean(axis=0)
    exit_dir = np.array([1.0, 0.3, 0.0]) / np.linalg.norm([1.0, 0.3, 0.0])
    skipped, refused = 0, 0
    for k in range(400):
        p = c + 2e-4 * k * exit_dir
        expected = float(ws.signed_distance(p)[0]) > WORKSPACE_SLACK_M
        before = solver._checked
        try:
            solver._check_workspace(p)
            assert not expected
            skipped += solver._checked is before
        except Unreachable:
            assert expected
            refused += 1
    assert refused > 0 and skipped > 0  # the path leaves the hull, and some checks were skipped
