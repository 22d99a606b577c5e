"""Closed-chain statics of the parallel robot (pcr_core.ParallelRobot): symmetric closed forms,
analytic Jacobian, warm starts, batches, input checks, configuration files. Real solver, no mocks.
"""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest

from pcr_core import ConvergenceError, ParallelRobot, PCRInputError, RobotConfig
from pcr_core.tension_vector import random_tensions

PRESETS = ("paper", "accurate")


@pytest.fixture(scope="module", params=PRESETS)
def robot(request):
    return ParallelRobot.from_preset(request.param)


@pytest.fixture(scope="module")
def accurate():
    return ParallelRobot.from_preset("accurate")


def axial_stiffness(robot) -> float:
    return robot.material.youngs_modulus * robot.material.area


def assert_no_rotation(eq, atol=1e-12):
    np.testing.assert_allclose(eq.rotation, np.eye(3), atol=atol)


# ------------------------------------------------------------------------- symmetric closed forms
def test_zero_tensions_rest_pose(robot):
    eq = robot.solve(np.zeros(9))
    assert eq.converged
    np.testing.assert_allclose(eq.position, [0.0, 0.0, 0.3], atol=1e-14)
    np.testing.assert_allclose(robot.rest_position, [0.0, 0.0, 0.3])
    assert_no_rotation(eq, 1e-14)
    np.testing.assert_allclose(eq.tip_forces, 0.0, atol=1e-14)


@pytest.mark.parametrize("T", [2.5, 10.0, 20.0])
def test_all_equal_tensions_pure_vertical_drop(robot, T):
    """Legs compress by the tendon load alone (strain -3T/(EA)); by symmetry no tip force."""
    eq = robot.solve(np.full(9, T))
    assert eq.converged
    drop = 3.0 * T * robot.leg_length / axial_stiffness(robot)
    np.testing.assert_allclose(eq.position, [0.0, 0.0, robot.leg_length - drop], atol=1e-12)
    assert_no_rotation(eq)
    np.testing.assert_allclose(eq.tip_forces, 0.0, atol=1e-9)


@pytest.mark.parametrize("T", [5.0, 20.0])
def test_tendon_zero_of_each_leg_keeps_platform_centred(robot, T):
    eq = robot.solve(np.tile([T, 0.0, 0.0], 3))
    assert eq.converged
    np.testing.assert_allclose(eq.position[:2], 0.0, atol=1e-12)
    assert_no_rotation(eq)
    assert eq.position[2] < robot.leg_length - 1e-4  # the legs bend out and down


def test_threefold_symmetry_of_the_response(robot):
    """Rotating the tension pattern by one leg rotates the platform position by 120 deg."""
    T = np.array([7.0, 1.0, 3.0, 0.0, 12.0, 2.0, 5.0, 0.5, 9.0])
    p0 = robot.solve(T).position
    p1 = robot.solve(np.roll(T, 3)).position
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(p1, Rz @ p0, atol=1e-10)


def test_single_tendon_moves_platform_toward_its_leg_side(accurate):
    """Pulling leg 0's tendon 0 (radially outward side) bends leg 0 out: the platform moves +x."""
    T = np.zeros(9)
    T[0] = 15.0
    eq = accurate.solve(T)
    assert eq.converged and eq.position[0] > 1e-3 and abs(eq.position[1]) < 1e-10


# ------------------------------------------------------------------------- Jacobian
def fd_jacobian(robot, x, T, h=1e-6):
    nx = x.size
    J = np.empty((nx, nx))
    one = np.ones(1)
    for j in range(nx):
        dx = np.zeros((1, nx))
        dx[0, j] = h
        rp = robot.residual(robot.retract(x[None], dx, one), T[None], jacobian=False)[0][0]
        rm = robot.residual(robot.retract(x[None], -dx, one), T[None], jacobian=False)[0][0]
        J[:, j] = (rp - rm) / (2 * h)
    dT = np.empty((nx, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = h
        rp = robot.residual(x[None], (T + e)[None], jacobian=False)[0][0]
        rm = robot.residual(x[None], (T - e)[None], jacobian=False)[0][0]
        dT[:, j] = (rp - rm) / (2 * h)
    return J, dT


def loaded_robot(preset):
    cfg = RobotConfig.from_preset(preset)
    cfg = dataclasses.replace(
        cfg,
        gravity=(0.0, 0.0, -9.81),
        platform_mass=0.05,
        external_force=(0.3, -0.2, -0.5),
        external_moment=(0.01, 0.0, -0.02),
    )
    return ParallelRobot(cfg)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("loads", [False, True], ids=["unloaded", "gravity+wrench"])
def test_analytic_jacobian_equals_finite_differences(preset, loads):
    robot = loaded_robot(preset) if loads else ParallelRobot.from_preset(preset)
    rng = np.random.default_rng(11)
    T = rng.uniform(0.0, 20.0, 9)
    eq = robot.solve(T)
    assert eq.converged
    # away from equilibrium so that every term (tip forces, rotation, strains) is exercised
    x = eq.state + rng.normal(0.0, 1e-2, robot.nx)
    _, J, dT = robot.residual(x[None], T[None])
    J_fd, dT_fd = fd_jacobian(robot, x, T)
    scale = robot.row_scale[:, None]  # compare dimensionless rows
    assert np.abs((J[0] - J_fd) * scale).max() < 1e-6 * np.abs(J[0] * scale).max()
    assert np.abs((dT[0] - dT_fd) * scale).max() < 1e-6 * np.abs(dT[0] * scale).max()


def test_newton_converges_quadratically(accurate):
    """Exact Jacobian: a handful of iterations from rest even at the bounds."""
    eq = accurate.solve(np.array([20.0, 0, 0, 0, 20.0, 0, 0, 0, 20.0]))
    assert eq.converged and eq.iterations <= 8 and eq.residual_norm <= accurate.tol


# ------------------------------------------------------------------------- equilibrium checks
def test_residual_vanishes_and_forces_balance(robot):
    T = random_tensions(robot, 1, 5)[0]
    eq = robot.solve(T)
    r, _, _ = robot.residual(eq.state[None], T[None], jacobian=False)
    assert np.abs(r[0] * robot.row_scale).max() <= robot.tol
    np.testing.assert_allclose(eq.tip_forces.sum(axis=0), 0.0, atol=1e-9)
    arms = (eq.rotation @ robot.attachments.T).T
    np.testing.assert_allclose(np.cross(arms, eq.tip_forces).sum(axis=0), 0.0, atol=1e-10)


@pytest.mark.parametrize("preset", PRESETS)
def test_gravity_platform_drops_and_forces_balance(preset):
    mass = 0.1
    base = ParallelRobot(dataclasses.replace(RobotConfig.from_preset(preset), platform_mass=mass))
    down = ParallelRobot(
        dataclasses.replace(RobotConfig.from_preset(preset), platform_mass=mass, gravity=(0.0, 0.0, -9.81))
    )
    side = ParallelRobot(
        dataclasses.replace(RobotConfig.from_preset(preset), platform_mass=mass, gravity=(-9.81, 0.0, 0.0))
    )
    T = np.zeros(9)
    ref = base.solve(T)
    np.testing.assert_allclose(ref.position, [0.0, 0.0, 0.3], atol=1e-14)  # mass without gravity
    eq = down.solve(T)
    assert eq.converged
    np.testing.assert_allclose(eq.position[:2], 0.0, atol=1e-10)
    assert eq.position[2] < 0.3 - 1e-5
    assert_no_rotation(eq, 1e-10)
    # the legs carry the platform weight: sum of forces on the tips = the platform load
    np.testing.assert_allclose(eq.tip_forces.sum(axis=0), [0.0, 0.0, -9.81 * mass], atol=1e-9)
    eq = side.solve(T)
    assert eq.converged and eq.position[0] < -1e-4 and abs(eq.position[1]) < 1e-9
    np.testing.assert_allclose(eq.tip_forces.sum(axis=0), [-9.81 * mass, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("preset", PRESETS)
def test_external_wrench_balance(preset):
    f, m = np.array([0.5, -0.3, -1.0]), np.array([0.02, -0.01, 0.03])
    robot = ParallelRobot(
        dataclasses.replace(
            RobotConfig.from_preset(preset), external_force=tuple(f), external_moment=tuple(m)
        )
    )
    eq = robot.solve(np.array([3.0, 0, 1, 0, 4, 0, 2, 2, 0]))
    assert eq.converged
    np.testing.assert_allclose(eq.tip_forces.sum(axis=0), f, atol=1e-9)
    arms = (eq.rotation @ robot.attachments.T).T
    np.testing.assert_allclose(np.cross(arms, eq.tip_forces).sum(axis=0), m, atol=1e-10)
    # a push along +x moves the platform along +x
    assert eq.position[0] > ParallelRobot.from_preset(preset).solve(eq.tensions).position[0]


# ------------------------------------------------------------------------- warm start / batch
def test_cold_and_warm_starts_agree(robot):
    Ts = random_tensions(robot, 4, 21)
    prev = robot.solve(Ts[0])
    for T in Ts[1:]:
        cold = robot.solve(T)
        near = robot.solve(np.clip(T + 0.05, *robot.tension_bounds))
        for guess in (prev, near, near.state):
            warm = robot.solve(T, guess=guess)
            assert warm.converged
            np.testing.assert_allclose(warm.position, cold.position, atol=1e-9)
            np.testing.assert_allclose(warm.rotation, cold.rotation, atol=1e-9)
        assert robot.solve(T, guess=near).iterations <= cold.iterations
        prev = cold


@pytest.mark.parametrize("n", [3, 40], ids=["serial", "parallel"])
def test_solve_batch_equals_row_by_row(robot, n):
    Ts = random_tensions(robot, n, 7)
    Ts[0] = 0.0
    Ts[-1] = robot.tension_bounds[1]
    batch = robot.solve_batch(Ts)
    assert len(batch) == n and batch.positions.shape == (n, 3) and batch.rotations.shape == (n, 3, 3)
    assert batch.tip_forces.shape == (n, 3, 3) and batch.states.shape == (n, robot.nx)
    assert batch.converged.all()
    for i in range(n):
        eq = robot.solve(Ts[i])
        np.testing.assert_allclose(batch.positions[i], eq.position, atol=1e-12)
        np.testing.assert_allclose(batch.rotations[i], eq.rotation, atol=1e-12)
        np.testing.assert_allclose(batch.tip_forces[i], eq.tip_forces, atol=1e-8)
        assert batch.iterations[i] == eq.iterations
    # warm-started batch from its own solution: no Newton step needed
    again = robot.solve_batch(Ts, guess=batch)
    assert again.converged.all() and np.all(again.iterations == 0)


# ------------------------------------------------------------------------- bad input
BAD_TENSIONS = {
    "nan": [1.0] * 8 + [float("nan")],
    "inf": [1.0] * 8 + [float("inf")],
    "short": [1.0] * 8,
    "long": [1.0] * 10,
    "2d": [[1.0] * 9],
    "negative": [1.0] * 8 + [-0.5],
    "above max": [1.0] * 8 + [20.5],
    "text": ["a"] * 9,
}


@pytest.mark.parametrize("case", list(BAD_TENSIONS))
def test_bad_tensions_raise_and_change_nothing(accurate, case):
    good = np.array([4.0, 0, 1, 2, 0, 0, 0, 3, 0])
    before = accurate.solve(good)
    fp = accurate.fingerprint()
    bad = BAD_TENSIONS[case]
    with pytest.raises(PCRInputError):
        accurate.solve(bad)
    with pytest.raises(PCRInputError):
        accurate.solve(bad, guess=before)
    after = accurate.solve(good)
    assert accurate.fingerprint() == fp
    np.testing.assert_array_equal(after.position, before.position)


def test_bad_batch_and_guess_raise(accurate):
    with pytest.raises(PCRInputError):
        accurate.solve_batch(np.ones((4, 8)))
    with pytest.raises(PCRInputError):
        accurate.solve_batch(np.ones(9))
    Ts = np.ones((3, 9))
    Ts[1, 4] = np.nan
    with pytest.raises(PCRInputError):
        accurate.solve_batch(Ts)
    Ts[1, 4] = 25.0
    with pytest.raises(PCRInputError):
        accurate.solve_batch(Ts)
    with pytest.raises(PCRInputError):
        accurate.solve(np.ones(9), guess=np.zeros(accurate.nx + 1))
    bad = np.zeros(accurate.nx)
    bad[0] = np.nan
    with pytest.raises(PCRInputError):
        accurate.solve(np.ones(9), guess=bad)
    assert isinstance(PCRInputError("x"), ValueError)


def test_empty_batch(accurate):
    batch = accurate.solve_batch(np.zeros((0, 9)))
    assert len(batch) == 0 and batch.positions.shape == (0, 3)


def test_input_array_not_modified(accurate):
    T = np.array([4.0, 0, 1, 2, 0, 0, 0, 3, 0])
    copy = T.copy()
    eq = accurate.solve(T)
    state = eq.state.copy()
    accurate.solve(T + 1.0, guess=eq)
    np.testing.assert_array_equal(T, copy)
    np.testing.assert_array_equal(eq.state, state)


# ------------------------------------------------------------------------- non-convergence
def test_non_convergence_is_reported():
    robot = ParallelRobot.from_preset("accurate", max_iter=1)
    T = np.array([20.0, 0, 0, 0, 20.0, 0, 0, 0, 20.0])
    eq = robot.solve(T)
    assert not eq.converged and eq.iterations == 1 and eq.residual_norm > robot.tol
    with pytest.raises(ConvergenceError) as info:
        robot.solve(T, raise_on_failure=True)
    assert isinstance(info.value, RuntimeError)
    assert info.value.result is not None and not info.value.result.converged
    batch = robot.solve_batch(np.stack([np.zeros(9), T]))
    assert batch.converged.tolist() == [True, False]


# ------------------------------------------------------------------------- configuration
def test_empty_robot_file_is_refused(tmp_path):
    """An empty robot file is a mistake, not the default robot: refused with its reason."""
    for text in ("", "\n", "# nothing\n", "{}\n"):
        path = tmp_path / "robot.yaml"
        path.write_text(text)
        with pytest.raises(PCRInputError, match="empty"):
            ParallelRobot.from_file(path)


def test_config_from_yaml_and_json(tmp_path):
    (tmp_path / "robot.yaml").write_text("preset: paper\nyoungs_modulus: 2.0e+6\ntension_max: 15\n")
    (tmp_path / "robot.json").write_text(
        json.dumps(
            {
                "youngs_modulus": 2.0e6,
                "tension_max": 15,
                "orders": {"bend_x": 0, "bend_y": 0, "elongation": 0},
            }
        )
    )
    ry = ParallelRobot.from_file(tmp_path / "robot.yaml")
    rj = ParallelRobot.from_file(tmp_path / "robot.json")
    assert ry.config.youngs_modulus == 2.0e6 and ry.config.orders == {
        "bend_x": 0,
        "bend_y": 0,
        "elongation": 0,
    }
    np.testing.assert_array_equal(ry.tension_bounds[1], np.full(9, 15.0))
    assert ry.fingerprint() == rj.fingerprint()
    T = np.full(9, 10.0)
    drop = 0.3 - ry.solve(T).position[2]
    assert drop == pytest.approx(3 * 10.0 * 0.3 / (2e6 * np.pi * 0.03**2), rel=1e-10)
    with pytest.raises(PCRInputError):
        ry.solve(np.full(9, 16.0))


@pytest.mark.parametrize(
    "name,text",
    [
        ("unknown.yaml", "youngs_modulus: 1.0e6\nyoungs_modulos: 2\n"),
        ("corrupt.yaml", "youngs_modulus: [1, 2\n  : :\n"),
        ("corrupt.json", '{"youngs_modulus": 1e6,'),
        ("list.json", "[1, 2, 3]"),
        ("negative.json", '{"youngs_modulus": -1}'),
        ("preset.json", '{"preset": "nope"}'),
        ("orders.json", '{"orders": {"bend_z": 1}}'),
        ("bounds.json", '{"tension_min": 5, "tension_max": 1}'),
        ("null_orders.yaml", "orders:\n"),
        ("null_angles.yaml", "leg_angles_deg:\n"),
        ("text_gravity.json", '{"gravity": "abc"}'),
        ("text_order.json", '{"orders": {"bend_x": "a"}}'),
        ("fractional_gauss.json", '{"n_gauss": 5.5}'),
    ],
)
def test_bad_config_files_raise(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(PCRInputError):
        ParallelRobot.from_file(path)


def test_yaml_plain_scientific_notation_accepted(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text("youngs_modulus: 2e6\n")
    assert ParallelRobot.from_file(path).config.youngs_modulus == 2e6


def test_missing_config_file_raises(tmp_path):
    with pytest.raises(PCRInputError):
        ParallelRobot.from_file(tmp_path / "absent.yaml")


def test_fingerprint_stable_and_sensitive():
    a, b = ParallelRobot.from_preset("accurate"), ParallelRobot.from_preset("accurate")
    assert a.fingerprint() == b.fingerprint() and len(a.fingerprint()) == 64
    rt = ParallelRobot(RobotConfig.from_dict(a.config.to_dict()))
    assert rt.fingerprint() == a.fingerprint()
    assert ParallelRobot.from_preset("paper").fingerprint() != a.fingerprint()
    for change in (
        dict(youngs_modulus=1.1e6),
        dict(tendon_offset=0.021),
        dict(n_gauss=6),
        dict(gravity=(0.0, 0.0, -9.81)),
        dict(orders={**a.config.orders, "torsion": 2}),
    ):
        other = ParallelRobot(dataclasses.replace(RobotConfig.from_preset("accurate"), **change))
        assert other.fingerprint() != a.fingerprint(), change


def test_describe_is_json(robot):
    d = json.loads(json.dumps(robot.describe()))
    assert d["fingerprint"] == robot.fingerprint()
    assert d["derived"]["ea_n"] == pytest.approx(2827.4334, rel=1e-6)
    assert d["derived"]["unknowns"] == robot.nx
    assert d["tension_order"][:4] == ["leg0_t0", "leg0_t1", "leg0_t2", "leg1_t0"]


def test_paper_preset_dimensions():
    robot = ParallelRobot.from_preset("paper")
    assert robot.n_dof == 3 and 3 * robot.n_dof + 6 == 15 and robot.n_tensions == 9


def test_robot_pickles(robot):
    clone = pickle.loads(pickle.dumps(robot))
    assert clone.fingerprint() == robot.fingerprint()
    T = random_tensions(robot, 1, 9)[0]
    np.testing.assert_array_equal(clone.solve(T).position, robot.solve(T).position)


# ------------------------------------------------------------------------- backbones
def test_backbones_shape_and_end_points(robot):
    eq = robot.solve(np.array([6.0, 0, 2, 0, 9, 0, 1, 1, 4]))
    pts = robot.backbones(eq, n_points=25)
    assert pts.shape == (3, 25, 3)
    np.testing.assert_allclose(pts[:, 0], robot.base_frames[:, :3, 3], atol=1e-15)
    phi = np.deg2rad([0.0, 120.0, 240.0])
    np.testing.assert_allclose(pts[:, 0], 0.1 * np.stack([np.cos(phi), np.sin(phi), 0 * phi], -1), atol=1e-15)
    tips = eq.position + (eq.rotation @ robot.attachments.T).T
    np.testing.assert_allclose(pts[:, -1], tips, atol=1e-9)
    # the legs keep their length (to the axial strain): polyline length ~ L
    lengths = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    assert np.all(np.abs(lengths - robot.leg_length) < 0.01 * robot.leg_length)
    assert robot.backbones(eq.state, n_points=5).shape == (3, 5, 3)


def test_state_layout_names_the_state(accurate):
    """robot.layout: the named slices partition the state; solve_state/equilibrium agree with solve."""
    robot = accurate
    L = robot.layout
    idx = np.concatenate([np.arange(robot.nx)[s] for s in (L.q, L.p, L.r, L.l)])
    assert np.array_equal(idx, np.arange(robot.nx)) and L.nx == robot.nx
    assert [L.leg(i) for i in range(3)] == [slice(i * L.n_dof, (i + 1) * L.n_dof) for i in range(3)]
    T = np.linspace(1.0, 9.0, 9)
    eq = robot.solve(T)
    sol = robot.solve_state(T)
    back = robot.equilibrium(sol)
    assert np.array_equal(back.state, eq.state) and np.array_equal(back.position, eq.state[L.p])
    assert np.array_equal(back.tip_forces[1], eq.state[L.tip_force(1)])
    # the solution's sensitivity is d(state)/dT: compare with a central difference
    h = 1e-4
    dT = np.zeros(9)
    dT[4] = h
    fd = (robot.solve(T + dT, guess=eq).state - robot.solve(T - dT, guess=eq).state) / (2 * h)
    assert np.abs(sol.sensitivity()[:, 4] - fd)[L.p].max() < 1e-6 * max(1.0, np.abs(fd[L.p]).max())
    batch = robot.solve_states(np.stack([T, T + 1.0]), eq.state)
    assert batch.converged.all() and np.array_equal(batch.x[0], sol.x[0])
    with pytest.raises(PCRInputError):
        robot.solve_state(np.full(9, np.nan))
