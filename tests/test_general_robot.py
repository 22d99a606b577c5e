"""Statics of robots other than the paper's (issue 19): N legs, M tendons per leg, per-leg properties,
per-tendon gain and bias; exact derivatives, balance, symmetry, the paper robot unchanged."""

import numpy as np
import pytest
from chain_checks import assert_jacobians_match_finite_differences

from pcr_core.closed_chain import ParallelRobot
from pcr_core.config import RobotConfig
from pcr_core.errors import PCRInputError
from pcr_core.lie import so3_exp


def _four_by_two(**leg_overrides):
    """A four-leg robot with two opposite tendons per leg (each leg may override its keys)."""
    legs = [{"tendons": [{"angle_deg": 90}, {"angle_deg": 270}]} for _ in range(4)]
    for i, extra in leg_overrides.items():
        legs[int(i[1:])].update(extra)
    return RobotConfig.from_dict({"preset": "paper", "legs": legs})


@pytest.fixture(scope="module")
def four():
    return ParallelRobot(_four_by_two())


@pytest.fixture(scope="module")
def mixed():
    """Legs of different length, stiffness and tendon counts, with per-tendon gain and bias."""
    c = RobotConfig.from_dict(
        {
            "preset": "paper",
            "legs": [
                {"length": 0.32, "tendons": [{"angle_deg": 0, "tension_gain": 0.8, "tension_bias": 0.3}]},
                {
                    "youngs_modulus": 1.5e6,
                    "rod_radius": 0.025,
                    "tendons": [{"angle_deg": 60}, {"angle_deg": 200}],
                },
                {"density": 1500, "tendons": [{"angle_deg": a, "offset": 0.015} for a in (0, 120, 240)]},
            ],
            "gravity": [0.0, 0.0, -9.81],
            "platform_mass": 0.02,
        }
    )
    return ParallelRobot(c)


def test_sizes_from_the_robot_file(four, mixed):
    assert (four.n_legs, four.n_tensions, four.tendons_per_leg) == (4, 8, (2, 2, 2, 2))
    assert four.nx == 4 * four.n_dof + 6 + 12
    assert mixed.tension_names == ("leg0_t0", "leg1_t0", "leg1_t1", "leg2_t0", "leg2_t1", "leg2_t2")
    lo, hi = mixed.tension_bounds
    assert lo.shape == hi.shape == (6,)
    with pytest.raises(PCRInputError, match="expected 8 tensions"):
        four.solve(np.ones(9))
    with pytest.raises(PCRInputError, match=r"shape \(N, 6\)"):
        mixed.solve_batch(np.ones((2, 9)))


def test_equilibrium_balance_and_batch(four, mixed):
    for robot in (four, mixed):
        rng = np.random.default_rng(3)
        T = rng.uniform(0.5, 6.0, robot.n_tensions)
        eq = robot.solve(T)
        assert eq.converged and eq.tip_forces.shape == (robot.n_legs, 3)
        R = eq.rotation
        arms = (R @ robot.attachments.T).T
        f = robot.platform_force
        # platform: the joint forces on the tips are minus those on the platform
        np.testing.assert_allclose(eq.tip_forces.sum(axis=0), f, atol=1e-9 * max(1.0, np.abs(f).max()))
        np.testing.assert_allclose(
            np.cross(arms, eq.tip_forces).sum(axis=0), robot.platform_moment, atol=1e-10
        )
        batch = robot.solve_batch(np.stack([T, 0.5 * T]))
        assert batch.converged.all()
        np.testing.assert_allclose(batch.positions[0], eq.position, atol=1e-10)
        assert robot.backbones(eq, 7).shape == (robot.n_legs, 7, 3)


def test_jacobians_equal_finite_differences(mixed):
    robot = mixed
    rng = np.random.default_rng(0)
    T = rng.uniform(1.0, 5.0, robot.n_tensions)
    x = robot.solve(T).state + 1e-3 * rng.standard_normal(robot.nx)
    J, D = assert_jacobians_match_finite_differences(robot, x, T)
    # the implicit-function sensitivity (block-condensed) against the dense solve and finite differences
    eq = robot.solve(T)
    _, J, D = robot.residual(eq.state[None], T[None])
    X = robot.state_sensitivity(J[0], D[0])
    np.testing.assert_allclose(X, -np.linalg.solve(J[0], D[0]), atol=1e-10 * np.abs(X).max())
    dp, _ = robot.sensitivity(eq)
    j = 0
    step = np.zeros(robot.n_tensions)
    step[j] = 1e-2  # central differences of solutions converged to 1e-10 (scaled residual)
    fd = (robot.solve(T + step, guess=eq).position - robot.solve(T - step, guess=eq).position) / 2e-2
    np.testing.assert_allclose(dp[:, j], fd, atol=1e-5 * np.abs(dp).max())


def test_gain_and_bias_are_the_applied_tension():
    """A tendon with gain g and bias b commanded T acts as an ideal tendon at g T + b."""
    legs = [{"tendons": [{"angle_deg": a} for a in (0, 120, 240)]} for _ in range(3)]
    legs[1]["tendons"][2].update(tension_gain=0.7, tension_bias=0.4)
    robot = ParallelRobot(RobotConfig.from_dict({"preset": "paper", "legs": legs}))
    ideal = ParallelRobot.from_preset("paper")
    T = np.linspace(1.0, 5.0, 9)
    applied = T.copy()
    applied[5] = 0.7 * T[5] + 0.4
    a, b = robot.solve(T), ideal.solve(applied)
    assert np.abs(a.position - b.position).max() < 1e-12 and np.abs(a.rotation - b.rotation).max() < 1e-12
    dp_a, _ = robot.sensitivity(a)
    dp_b, _ = ideal.sensitivity(b)
    np.testing.assert_allclose(dp_a[:, 5], 0.7 * dp_b[:, 5], atol=1e-14)
    np.testing.assert_allclose(dp_a[:, :5], dp_b[:, :5], atol=1e-14)


def test_legs_spelled_out_give_the_paper_numbers_bit_for_bit():
    flat = ParallelRobot.from_preset("accurate")
    spelled = ParallelRobot(RobotConfig.from_dict({"legs": [{}, {}, {}]}))
    T = np.linspace(0.5, 8.0, 9)
    a, b = flat.solve(T), spelled.solve(T)
    assert np.array_equal(a.state, b.state)


def test_rotated_symmetric_robot_gives_the_rotated_pose(four):
    """Four identical legs at 90 deg: turning the tension pattern by one leg turns the pose by 90 deg."""
    T = np.array([1.0, 4.0, 2.5, 0.5, 3.0, 1.5, 0.8, 2.0])
    eq = four.solve(T)
    turned = four.solve(np.roll(T, 2))  # leg i's tensions on leg i + 1
    Rz = so3_exp(np.array([[0.0, 0.0, np.pi / 2]]))[0]
    assert eq.converged and turned.converged
    np.testing.assert_allclose(turned.position, Rz @ eq.position, atol=1e-12)
    np.testing.assert_allclose(turned.rotation, Rz @ eq.rotation @ Rz.T, atol=1e-11)


def test_six_legs_solve():
    legs = [{"tendons": [{"angle_deg": 90}]} for _ in range(6)]
    robot = ParallelRobot(RobotConfig.from_dict({"preset": "paper", "legs": legs}))
    eq = robot.solve(np.full(6, 3.0))
    assert eq.converged and robot.n_tensions == 6
    # equal tangential tendons twist the platform about z, keeping it centred
    assert np.abs(eq.position[:2]).max() < 1e-12 and abs(eq.rotation[0, 1]) > 1e-3


def test_fixed_joints_and_single_robots_are_solved():
    """No longer refused (their physics: tests/test_fixed_joints.py, tests/test_single_robot.py)."""
    for data in ({"platform_joint": "fixed"}, {"platform": False, "legs": [{}]}):
        robot = ParallelRobot(RobotConfig.from_dict(data))
        assert robot.solve(np.linspace(0.5, 3.0, robot.n_tensions)).converged


def test_inverse_of_a_redundant_robot(four):
    """Eight tensions for a position (3) or a pose (6): exact, bounded, tracking; re-simulated."""
    rest = four.solve(np.full(8, 1.0))
    res = four.inverse(rest.position + np.array([0.002, -0.001, -0.002]))
    assert res.converged and res.reachable and res.tensions.shape == (8,)
    lo, hi = four.tension_bounds
    assert np.all(res.tensions >= lo) and np.all(res.tensions <= hi)
    assert np.linalg.norm(four.solve(res.tensions).position - res.target) <= 1e-6
    for k in range(1, 4):
        res = four.inverse(res.target + np.array([2e-4 * k, 0.0, 0.0]), guess=res)
        assert res.converged and np.linalg.norm(four.solve(res.tensions).position - res.target) <= 1e-6
    pose = four.inverse(res.position, orientation=res.rotation, guess=res)
    assert pose.converged and pose.error <= 1e-6


def test_under_actuated_targets_are_refused_with_what_it_can_take():
    legs = [{"tendons": [{"angle_deg": 90}]} for _ in range(3)]
    robot = ParallelRobot(RobotConfig.from_dict({"preset": "paper", "legs": legs}))
    eq = robot.solve(np.full(3, 2.0))
    with pytest.raises(PCRInputError, match=r"3 tensions, too few for a pose \(6 DOF\).*position targets"):
        robot.inverse(eq.position, orientation=np.eye(3))
    res = robot.inverse(eq.position)  # square: the position is reached
    assert res.converged and np.linalg.norm(robot.solve(res.tensions).position - eq.position) <= 1e-6


def test_pcr_solve_takes_the_robot_files_tensions(tmp_path, capsys):
    import json

    import yaml

    from pcr_core.cli.main import main

    path = tmp_path / "four.yaml"
    path.write_text(yaml.safe_dump(_four_by_two().to_dict()))
    T = [1.0, 2.0, 0.5, 3.0, 1.5, 1.0, 2.5, 0.5]
    assert main(["solve", "--robot", str(path), "--tensions", ",".join(map(str, T)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    robot = ParallelRobot.from_file(path)
    np.testing.assert_allclose(out["position_m"], robot.solve(T).position, atol=1e-12)
    assert out["tensions_n"] == T and out["converged"] is True
    assert main(["solve", "--robot", str(path), "--tensions", "1,2,3,4,5,6,7,8,9"]) == 2
    err = capsys.readouterr().err
    assert "--tensions needs 8 values (leg0_t0" in err and "Traceback" not in err
