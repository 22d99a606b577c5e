"""Fixed platform joints (issue 19): each leg's tip frame clamped to the platform in the leg's rest
orientation, a joint wrench (force and moment) per leg. Exact derivatives, the joint and every leg
and the platform in balance, symmetry, stiffer in tilt than spherical joints, the exact inverse, the
paper robot's (spherical) numbers unchanged."""

from pathlib import Path

import numpy as np
import pytest
from chain_balance import leg_balance_residuals, platform_balance
from chain_checks import assert_derivatives_near_an_equilibrium, assert_exact_inverse

from pcr_core.closed_chain import ParallelRobot
from pcr_core.config import RobotConfig
from pcr_core.errors import PCRInputError
from pcr_core.lie import so3_exp, so3_log

FIXED = Path(__file__).resolve().parents[1] / "config" / "robots" / "fixed_joints_3x3.yaml"


@pytest.fixture(scope="module")
def fixed():
    return ParallelRobot.from_file(FIXED)


@pytest.fixture(scope="module")
def loaded():
    """Fixed joints with routed tendons (helical, converging), legs of their own, gravity, a platform
    mass and an external wrench: every term of the rows."""
    legs = [
        {"tendons": [{"angle_deg": a, "helix_turns": 0.25, "tip_offset": 0.012} for a in (0, 120, 240)]},
        {"length": 0.32, "tendons": [{"angle_deg": 30}, {"angle_deg": 200, "tip_offset": 0.01}]},
        {"youngs_modulus": 1.4e6, "tendons": [{"angle_deg": a} for a in (0, 120, 240)]},
    ]
    return ParallelRobot(
        RobotConfig.from_dict(
            {
                "platform_joint": "fixed",
                "legs": legs,
                "gravity": [0.0, 0.0, -9.81],
                "platform_mass": 0.03,
                "external_force": [0.05, -0.02, 0.0],
                "external_moment": [0.002, -0.001, 0.003],
            }
        )
    )


def test_sizes_and_layout(fixed):
    n = fixed.n_dof
    assert fixed.joint_size == 6 and fixed.nx == 3 * n + 6 + 18
    L = fixed.layout
    assert L.tip_force(1) == slice(3 * n + 12, 3 * n + 15) and L.tip_moment(1) == slice(
        3 * n + 15, 3 * n + 18
    )
    assert L.tip_wrench(2) == slice(3 * n + 18, 3 * n + 24)
    paper = ParallelRobot.from_preset("accurate")
    assert paper.layout.tip_moment(0).stop - paper.layout.tip_moment(0).start == 0
    eq = paper.solve(np.linspace(0.5, 4.0, 9))
    assert np.array_equal(eq.tip_moments, np.zeros((3, 3)))


def test_rest_is_the_straight_robot(fixed):
    eq = fixed.solve(np.zeros(9))
    assert eq.converged and eq.iterations == 0
    np.testing.assert_allclose(eq.position, [0.0, 0.0, 0.3], atol=1e-15)
    assert np.array_equal(eq.rotation, np.eye(3))


@pytest.mark.parametrize("name", ["fixed", "loaded"])
def test_jacobians_equal_finite_differences(name, request):
    robot = request.getfixturevalue(name)
    rng = np.random.default_rng(2)
    T = rng.uniform(1.0, 6.0, robot.n_tensions)
    eq = assert_derivatives_near_an_equilibrium(robot, T, rng)  # 6 x 6 joint blocks in the condensation
    dp, _ = robot.sensitivity(eq)
    step = np.zeros(robot.n_tensions)
    step[1] = 1e-2
    fd = (robot.solve(T + step, guess=eq).position - robot.solve(T - step, guess=eq).position) / 2e-2
    np.testing.assert_allclose(dp[:, 1], fd, atol=1e-5 * np.abs(dp).max())


@pytest.mark.parametrize("name", ["fixed", "loaded"])
def test_joints_hold_and_every_part_is_in_balance(name, request):
    robot = request.getfixturevalue(name)
    T = np.linspace(0.5, 7.0, robot.n_tensions)[::-1]
    eq = robot.solve(T)
    assert eq.converged
    q = eq.state[robot.layout.q].reshape(robot.n_legs, robot.n_dof)
    for i, rod in enumerate(robot.rods):  # the tip frame is the platform's times the leg's rest frame
        g, _ = rod.kinematics(q[i], robot.base_frames[i], jacobian=False)
        np.testing.assert_allclose(g[-1, :3, 3], eq.position + eq.rotation @ robot.attachments[i], atol=1e-10)
        np.testing.assert_allclose(g[-1, :3, :3], eq.rotation @ robot.base_frames[i, :3, :3], atol=1e-10)
    assert np.abs(eq.tip_moments).max() > 1e-4  # the clamped legs carry moments into the platform
    for r, scale in leg_balance_residuals(robot, eq):
        assert np.abs(r).max() <= 1e-9 * scale
    force, moment = platform_balance(robot, eq)
    f_scale = max(np.abs(eq.tip_forces).max(), np.abs(robot.platform_force).max())
    m_scale = max(np.abs(eq.tip_moments).max(), np.abs(np.cross(robot.attachments, eq.tip_forces)).max())
    assert np.abs(force).max() <= 1e-9 * f_scale and np.abs(moment).max() <= 1e-9 * m_scale


def test_batch_and_warm_starts_agree(loaded):
    rng = np.random.default_rng(4)
    T = rng.uniform(0.5, 6.0, (5, loaded.n_tensions))
    batch = loaded.solve_batch(T)
    assert batch.converged.all() and batch.tip_moments.shape == (5, 3, 3)
    prev = None
    for i in range(5):
        eq = loaded.solve(T[i], guess=prev)
        assert eq.converged
        np.testing.assert_allclose(batch.positions[i], eq.position, atol=1e-10)
        np.testing.assert_allclose(batch.tip_moments[i], eq.tip_moments, atol=1e-9)
        prev = eq


def test_rotated_symmetric_robot_gives_the_rotated_pose(fixed):
    T = np.array([5.0, 1.0, 1.0, 1.0, 4.0, 1.0, 2.0, 2.0, 6.0])
    eq = fixed.solve(T)
    turned = fixed.solve(np.roll(T, 3))  # leg i's tensions on leg i + 1 (120 deg on)
    Rz = so3_exp(np.array([[0.0, 0.0, 2 * np.pi / 3]]))[0]
    assert eq.converged and turned.converged
    np.testing.assert_allclose(turned.position, Rz @ eq.position, atol=1e-12)
    np.testing.assert_allclose(turned.rotation, Rz @ eq.rotation @ Rz.T, atol=1e-11)
    np.testing.assert_allclose(turned.tip_moments[1], Rz @ eq.tip_moments[0], atol=1e-11)


def test_fixed_joints_are_stiffer_in_tilt_than_spherical_ones():
    """The same legs, the same tensions and external moment: the clamped platform tilts less. The
    legs' axial stiffness (E A / L on arms of 0.1 m) carries most of the tilt on either joint; the
    clamps add each leg's bending stiffness (of order E I / L), a few percent for this robot."""
    moment = {"external_moment": [0.01, 0.0, 0.0]}
    tilts = {}
    for joint in ("spherical", "fixed"):
        robot = ParallelRobot(RobotConfig.from_dict({**moment, "platform_joint": joint}))
        eq = robot.solve(np.full(9, 1.0))
        assert eq.converged
        tilts[joint] = float(np.linalg.norm(so3_log(eq.rotation)))
    assert tilts["spherical"] > 1e-5
    assert tilts["fixed"] < 0.97 * tilts["spherical"], tilts


def test_a_basis_that_cannot_move_the_tip_in_six_directions_is_refused():
    with pytest.raises(PCRInputError, match="fixed platform joints need legs whose strains") as err:
        ParallelRobot(RobotConfig.from_dict({"preset": "paper", "platform_joint": "fixed"}))
    assert "\n" not in str(err.value)


def test_exact_inverse_position_and_pose(fixed):
    rest = fixed.solve(np.full(9, 1.0))
    res = assert_exact_inverse(fixed, rest.position + np.array([0.002, -0.001, -0.002]))
    for k in range(1, 4):  # tracking: the compiled KKT step with 6 x 6 joint blocks
        res = fixed.inverse(res.target + np.array([2e-4 * k, 0.0, 0.0]), guess=res)
        assert res.converged and np.linalg.norm(fixed.solve(res.tensions).position - res.target) <= 1e-6
    # a pose the forward statics reach (tilted by tensions of one leg): position and orientation
    made = fixed.solve(np.array([6.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]))
    assert np.linalg.norm(so3_log(made.rotation)) > 1e-3
    pose = fixed.inverse(made.position, orientation=made.rotation, guess=res)
    assert pose.converged and pose.reachable and pose.error <= 1e-6
    again = fixed.solve(pose.tensions)
    assert np.linalg.norm(again.position - made.position) <= 1e-6
    assert np.linalg.norm(so3_log(made.rotation @ again.rotation.T)) <= 1e-6 / fixed.leg_length
