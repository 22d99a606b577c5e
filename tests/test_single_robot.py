"""Single continuum robots (issue 19, ``platform: false``): one leg with a free tip, solved by the
closed-chain solver as one fixed joint at the platform centre (the "platform" pose is the tip frame,
the platform mass and external wrench a dead tip load). Exact derivatives, balance, a closed form,
our independent one-rod solver (pcr_core.rod.Rod) and John Till's program, the exact inverse, the
CLI."""

import json
from pathlib import Path

import numpy as np
import pytest
from chain_balance import leg_balance_residuals, platform_balance
from chain_checks import assert_derivatives_near_an_equilibrium, assert_exact_inverse
from cli_run import pcr_inline

from pcr_core.closed_chain import ParallelRobot
from pcr_core.config import ACCURATE_ORDERS, PAPER_ORDERS, RobotConfig
from pcr_core.errors import PCRInputError
from pcr_core.io import read_mapping_file
from pcr_core.rod import Rod

ROOT = Path(__file__).resolve().parents[1]
SINGLE = ROOT / "config" / "robots" / "single_four_tendon.yaml"
TILL_FILE = ROOT / "config" / "robots" / "till_helical.yaml"
TILL = Path(__file__).parent / "data" / "till_tendon_variants.json"


def _single(**extra):
    return ParallelRobot(RobotConfig.from_dict({**read_mapping_file(SINGLE, "robot file"), **extra}))


@pytest.fixture(scope="module")
def single():
    return ParallelRobot.from_file(SINGLE)


@pytest.fixture(scope="module")
def loaded():
    """Routed tendons (helical, converging), gravity, a tip mass and an external tip wrench."""
    leg = {
        "base_radius": 0.0,
        "tendons": [
            {"angle_deg": 0, "helix_turns": 0.5},
            {"angle_deg": 90, "tip_offset": 0.01},
            {"angle_deg": 200, "helix_turns": -0.25, "tip_offset": 0.015},
        ],
    }
    return ParallelRobot(
        RobotConfig.from_dict(
            {
                "platform": False,
                "legs": [leg],
                "gravity": [0.0, 3.0, -9.81],
                "platform_mass": 0.01,
                "external_force": [0.02, 0.0, 0.01],
                "external_moment": [0.0, 0.001, -0.002],
            }
        )
    )


def test_sizes_and_rest(single):
    assert single.single and single.n_legs == 1 and single.n_tensions == 4
    assert single.nx == single.n_dof + 6 + 6 and single.joint_size == 6
    np.testing.assert_allclose(single.rest_position, [0.0, 0.0, 0.3])
    eq = single.solve(np.zeros(4))
    assert eq.converged and eq.iterations == 0 and np.array_equal(eq.rotation, np.eye(3))


@pytest.mark.parametrize("name", ["single", "loaded"])
def test_jacobians_equal_finite_differences(name, request):
    robot = request.getfixturevalue(name)
    rng = np.random.default_rng(7)
    assert_derivatives_near_an_equilibrium(robot, rng.uniform(0.5, 5.0, robot.n_tensions), rng)


@pytest.mark.parametrize("name", ["single", "loaded"])
def test_the_platform_is_the_free_tip_with_a_dead_load(name, request):
    robot = request.getfixturevalue(name)
    T = np.linspace(4.0, 0.5, robot.n_tensions)
    eq = robot.solve(T)
    assert eq.converged
    q = eq.state[robot.layout.q]
    g, _ = robot.rods[0].kinematics(q, robot.base_frames[0], jacobian=False)
    np.testing.assert_allclose(eq.position, g[-1, :3, 3], atol=1e-10 * robot.leg_length)
    np.testing.assert_allclose(eq.rotation, g[-1, :3, :3], atol=1e-10)
    # the platform rows: the tip carries exactly the dead load (f = f_ext, m = m_ext)
    np.testing.assert_allclose(eq.tip_forces[0], robot.platform_force, atol=1e-12)
    np.testing.assert_allclose(eq.tip_moments[0], robot.platform_moment, atol=1e-12)
    force, moment = platform_balance(robot, eq)
    assert np.abs(force).max() <= 1e-12 and np.abs(moment).max() <= 1e-12
    for r, scale in leg_balance_residuals(robot, eq):
        assert np.abs(r).max() <= 1e-9 * scale


def test_one_straight_tendon_bends_a_circular_arc():
    """No gravity, one straight tendon at offset rho pulled with T: constant bending moment T rho and
    axial force -T along the rod, so constant strains kappa_y = T rho / EI, nu_z = 1 - T / EA (the
    Cosserat model's axial compliance; no shear): a circular arc of the shortened length, in the
    accurate basis exactly."""
    rho, T, L, r, E = 0.02, 6.0, 0.3, 0.03, 1.0e5
    leg = {"base_radius": 0.0, "length": L, "rod_radius": r, "youngs_modulus": E}
    leg["tendons"] = [{"angle_deg": 0, "offset": rho}]
    robot = ParallelRobot(RobotConfig.from_dict({"platform": False, "legs": [leg]}))
    eq = robot.solve([T])
    assert eq.converged
    EI, EA = E * np.pi * r**4 / 4, E * np.pi * r**2
    kappa, nu = T * rho / EI, 1.0 - T / EA
    theta = kappa * L
    tip = nu / kappa * np.array([1.0 - np.cos(theta), 0.0, np.sin(theta)])
    assert np.linalg.norm(eq.position - tip) <= 1e-9 * L
    Ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    np.testing.assert_allclose(eq.rotation, Ry, atol=1e-9)
    assert theta > 0.5  # a real bend, not the linear regime


def test_matches_the_one_rod_solver():
    """The same rod, basis and quadrature in pcr_core.rod.Rod (its own Newton on the rod alone, the
    tip load as a dead wrench): tips to 1e-10 m, with gravity, a tip mass and an external wrench."""
    g, mass = np.array([1.5, 0.0, -9.81]), 0.02
    f_ext, m_ext = np.array([0.01, -0.03, 0.0]), np.array([0.0, 0.002, 0.001])
    robot = _single(
        gravity=g.tolist(), platform_mass=mass, external_force=f_ext.tolist(), external_moment=m_ext.tolist()
    )
    rod = Rod(tendon_angles_deg=(0.0, 90.0, 180.0, 270.0), orders=ACCURATE_ORDERS, n_gauss=5, gravity=g)
    for T in ([0.0, 0.0, 0.0, 0.0], [6.0, 0.0, 0.0, 1.0], [0.5, 8.0, 2.0, 0.0], [3.0, 3.0, 3.0, 3.0]):
        eq = robot.solve(T)
        sol = rod.solve(T, tip_force=f_ext + mass * g, tip_moment=m_ext)
        assert eq.converged and sol.converged
        assert np.linalg.norm(eq.position - sol.tip_position) <= 1e-10
        np.testing.assert_allclose(eq.rotation, sol.tip_rotation, atol=1e-9)


def test_a_basis_of_three_modes_takes_the_dense_step():
    """The paper's three modes cannot move the tip in six directions: the 6 x 6 tip compliance of the
    block solve is singular, but the single robot's Jacobian is not (its tip wrench is the dead load,
    its pose the tip's); the dense step solves it, as the one-rod solver at the same basis."""
    robot = _single(preset="paper")
    rod = Rod(tendon_angles_deg=(0.0, 90.0, 180.0, 270.0), orders=PAPER_ORDERS, n_gauss=5)
    T = [5.0, 0.0, 1.0, 2.0]
    eq, sol = robot.solve(T), rod.solve(T)
    assert eq.converged and sol.converged
    assert np.linalg.norm(eq.position - sol.tip_position) <= 1e-10
    target = robot.solve([6.0, 0.5, 1.0, 2.5]).position  # one the forward statics reach
    res = robot.inverse(target)
    assert res.converged and res.reachable
    assert np.linalg.norm(robot.solve(res.tensions).position - target) <= 1e-6


@pytest.mark.skipif(not TILL.exists(), reason="Till's reference tips not recorded")
def test_till_helical_robot_file_matches_his_program():
    """config/robots/till_helical.yaml through ParallelRobot against his tips (his parameters, the
    helical cases) to 1e-6 of L, at the discretisation of the one-rod test of tests/test_routed_tendons.py
    (order 10 in every mode, 240 quadrature points; the difference is our lumped weight)."""
    data = json.loads(TILL.read_text())
    orders = {m: 10 for m in ACCURATE_ORDERS}
    robot = ParallelRobot(
        RobotConfig.from_dict(
            {**read_mapping_file(TILL_FILE, "robot file"), "orders": orders, "n_gauss": 240}
        )
    )
    L = robot.leg_length
    cases = {k: c for k, c in data["cases"].items() if c["routing"] == "helical"}
    assert cases
    for name, case in cases.items():
        eq = robot.solve(case["tensions_n"])
        assert eq.converged, name
        err = float(np.linalg.norm(eq.position - np.asarray(case["tip_m"])))
        assert err <= 1e-6 * L, (name, err)
        if "tip_rotation" in case:
            np.testing.assert_allclose(eq.rotation, case["tip_rotation"], atol=1e-5)


def test_exact_inverse_of_positions_and_the_refused_pose(single):
    rest = single.solve(np.full(4, 1.0))
    res = assert_exact_inverse(single, rest.position + np.array([0.01, -0.005, -0.002]))
    for k in range(1, 4):
        res = single.inverse(res.target + np.array([0.0, 1e-3 * k, 0.0]), guess=res)
        assert res.converged and np.linalg.norm(single.solve(res.tensions).position - res.target) <= 1e-6
    with pytest.raises(PCRInputError, match="4 tensions, too few for a pose") as err:
        single.inverse(res.position, orientation=np.eye(3))
    assert "position targets (3 DOF) only" in str(err.value) and "\n" not in str(err.value)


def test_a_base_angle_turns_the_tip_frame():
    """A single robot whose base frame is turned about z: the same tip frame, turned."""
    turned = ParallelRobot(
        RobotConfig.from_dict(
            {
                **read_mapping_file(SINGLE, "robot file"),
                "legs": [{**read_mapping_file(SINGLE, "robot file")["legs"][0], "base_angle_deg": 90.0}],
            }
        )
    )
    plain = ParallelRobot.from_file(SINGLE)
    T = [5.0, 1.0, 0.0, 2.0]
    a, b = plain.solve(T), turned.solve(T)
    assert a.converged and b.converged
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(b.position, Rz @ a.position, atol=1e-12)
    np.testing.assert_allclose(b.rotation, Rz @ a.rotation, atol=1e-11)


def test_the_twist_is_measured_from_the_rest_orientation():
    """The inverse's twist term measures the tip's rotation about base z from its rest orientation (the
    leg's base frame): a single robot standing at base_angle_deg 30 takes the turned targets of the same
    robot at 0 with the same tensions, cold and tracking. Six helical tendons winding both ways give the
    least-effort problem room to twist the tip: with the twist about world z, the base angle counted as
    a twist of 0.52 rad and moved the tensions by up to 2 N."""
    tendons = [{"angle_deg": 60 * i, "offset": 0.02, "helix_turns": 0.5 * (-1) ** i} for i in range(6)]
    leg = {**read_mapping_file(SINGLE, "robot file")["legs"][0], "tendons": tendons}
    plain, turned = _single(legs=[leg]), _single(legs=[{**leg, "base_angle_deg": 30.0}])
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(turned.rest_rotation, Rz, atol=1e-15)
    a = b = None
    for k, T in enumerate(
        ([3.0, 2.0, 2.5, 1.5, 2.0, 3.0], [3.2, 2.1, 2.5, 1.8, 2.2, 2.9], [2.5, 1.5, 1.0, 3.0, 2.0, 2.0])
    ):
        target = plain.solve(T).position
        a = plain.inverse(target, guess=a)
        b = turned.inverse(Rz @ target, guess=b)
        assert a.reachable and b.reachable, (k, a.error, b.error)
        np.testing.assert_allclose(b.tensions, a.tensions, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.rotation, Rz @ a.rotation, atol=1e-9)
        np.testing.assert_allclose(b.cost, a.cost, rtol=1e-9)


# ------------------------------------------------------------------------------ the CLI
# (its entry function in this process: exit code, output and files as a subprocess would give them)
@pytest.mark.process
@pytest.mark.parametrize(
    "path", [SINGLE, ROOT / "config" / "robots" / "fixed_joints_3x3.yaml"], ids=lambda p: p.stem
)
def test_cli_solve_workspace_and_render(tmp_path, path):
    robot = ParallelRobot.from_file(path)
    T = np.linspace(3.0, 0.5, robot.n_tensions)
    proc = pcr_inline("solve", "--robot", str(path), "--tensions", ",".join(map(str, T)), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    eq = robot.solve(T)
    np.testing.assert_allclose(out["position_m"], eq.position, atol=1e-12)
    np.testing.assert_allclose(out["rotation"], eq.rotation, atol=1e-12)
    assert out["converged"] is True and out["tensions_n"] == T.tolist()
    ws = tmp_path / "ws"
    proc = pcr_inline(
        "workspace",
        "--robot",
        str(path),
        "--n-directions",
        "20",
        "--n-random",
        "40",
        "--no-progress",
        "--out",
        str(ws),
    )
    assert proc.returncode == 0, proc.stderr
    assert (ws / "workspace.npz").exists()
    png = tmp_path / "robot.png"
    proc = pcr_inline("render", "--robot", str(path), "--out", str(png))
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
