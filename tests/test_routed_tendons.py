"""Routed tendons (issue 19): converging (offset linear in s) and helical (psi linear in s) paths and
their combination in the cable actuation; exact derivatives, symmetry, and John Till's helical
tendon-robot example (tests/data/till_tendon_variants.json, recorded from his program)."""

import json
from pathlib import Path

import numpy as np
import pytest
from chain_checks import assert_jacobians_match_finite_differences

from pcr_core.closed_chain import ParallelRobot
from pcr_core.config import RobotConfig
from pcr_core.io import read_mapping_file
from pcr_core.lie import so3_exp
from pcr_core.rod import Rod, tendon_paths

TILL = Path(__file__).parent / "data" / "till_tendon_variants.json"
TILL_ROBOT = Path(__file__).parents[1] / "config" / "robots" / "till_helical.yaml"


def _routed(turns=0.25, tip_offset=0.012, preset="paper"):
    legs = [
        {"tendons": [{"angle_deg": a, "helix_turns": turns, "tip_offset": tip_offset} for a in (0, 120, 240)]}
        for _ in range(3)
    ]
    return ParallelRobot(RobotConfig.from_dict({"preset": preset, "legs": legs}))


@pytest.fixture(scope="module")
def routed():
    return _routed()


def test_paths_and_their_derivative():
    X = np.linspace(0.0, 1.0, 11)
    p = tendon_paths(X, 0.4, [30.0, 200.0], [0.02, 0.01], [0.005, 0.01], [0.5, -1.25])
    s = X * 0.4
    for j, (a, r0, r1, n) in enumerate(((30.0, 0.02, 0.005, 0.5), (200.0, 0.01, 0.01, -1.25))):
        psi = np.deg2rad(a) + 2 * np.pi * n * s / 0.4
        rho = r0 + (r1 - r0) * s / 0.4
        np.testing.assert_allclose(p[:, j, 0], rho * np.cos(psi), atol=1e-15)
        np.testing.assert_allclose(p[:, j, 1], rho * np.sin(psi), atol=1e-15)
        h = 1e-6
        plus = tendon_paths(X + h / 0.4, 0.4, a, r0, r1, n)[:, 0, :3]
        minus = tendon_paths(X - h / 0.4, 0.4, a, r0, r1, n)[:, 0, :3]
        np.testing.assert_allclose(p[:, j, 3:], (plus - minus) / (2 * h), atol=1e-8)
    straight = tendon_paths(X, 0.3, [0.0, 120.0], 0.02)
    assert np.all(straight[..., 3:] == 0.0)


def test_straight_routing_is_the_straight_kernel():
    """tip_offset = offset and no turns is the straight tendon: the paper robot's numbers bit for bit."""
    legs = [
        {"tendons": [{"angle_deg": a, "tip_offset": 0.02, "helix_turns": 0.0} for a in (0, 120, 240)]}
    ] * 3
    robot = ParallelRobot(RobotConfig.from_dict({"legs": legs}))
    flat = ParallelRobot.from_preset("accurate")
    T = np.linspace(0.5, 9.0, 9)
    assert np.array_equal(robot.solve(T).state, flat.solve(T).state)


def test_routed_jacobians_equal_finite_differences(routed):
    robot = routed
    rng = np.random.default_rng(5)
    T = rng.uniform(1.0, 6.0, robot.n_tensions)
    eq = robot.solve(T)
    assert eq.converged
    x = eq.state + 1e-3 * rng.standard_normal(robot.nx)
    J, D = assert_jacobians_match_finite_differences(robot, x, T)


def test_routed_platform_balance(routed):
    T = np.array([5.0, 1.0, 1.0, 1.0, 4.0, 1.0, 2.0, 2.0, 6.0])
    eq = routed.solve(T)
    assert eq.converged
    arms = (eq.rotation @ routed.attachments.T).T
    np.testing.assert_allclose(eq.tip_forces.sum(axis=0), 0.0, atol=1e-9 * np.abs(eq.tip_forces).max())
    np.testing.assert_allclose(np.cross(arms, eq.tip_forces).sum(axis=0), 0.0, atol=1e-9 * np.abs(arms).max())


def test_rotated_helical_robot_gives_the_rotated_pose(routed):
    T = np.array([5.0, 1.0, 1.0, 1.0, 4.0, 1.0, 2.0, 2.0, 6.0])
    eq = routed.solve(T)
    turned = routed.solve(np.roll(T, 3))  # leg i's tensions on leg i + 1 (120 deg on)
    Rz = so3_exp(np.array([[0.0, 0.0, 2 * np.pi / 3]]))[0]
    np.testing.assert_allclose(turned.position, Rz @ eq.position, atol=1e-12)
    np.testing.assert_allclose(turned.rotation, Rz @ eq.rotation @ Rz.T, atol=1e-11)


def test_helical_tendons_twist_the_leg():
    """Three equal helical tendons cancel in bending and shear and leave a torsional moment
    -3 T rho^2 psi' / |tang| (d x d' along z): the rod twists by about that over G Ix, times L."""
    T, rho, turns, L = 4.0, 0.02, 0.5, 0.3
    ts = [{"angle_deg": a, "offset": rho, "helix_turns": turns} for a in (0.0, 120.0, 240.0)]
    sol = Rod(length=L, tendons=ts).solve(np.full(3, T))
    straight = Rod(length=L).solve(np.full(3, T))
    dpsi = 2 * np.pi * turns / L
    moment = -3 * T * rho**2 * dpsi / np.hypot(1.0, rho * dpsi)
    GIx = 1e6 / 3.0 * np.pi * 0.03**4 / 2
    twist = np.arctan2(sol.tip_rotation[1, 0], sol.tip_rotation[0, 0])
    assert abs(np.arctan2(straight.tip_rotation[1, 0], straight.tip_rotation[0, 0])) < 1e-12
    assert np.hypot(*sol.tip_position[:2]) < 1e-12  # no bending
    np.testing.assert_allclose(twist, moment * L / GIx, rtol=0.02)


def _till_rods(data) -> dict:
    """config/robots/till_helical.yaml as a single rod (Rod.from_config: its orders and n_gauss), and
    the same file with the reference's other routings (straight, converging; gravity off)."""
    base = read_mapping_file(TILL_ROBOT, "robot")
    rods = {}
    for key, route in data["routings"].items():
        leg = dict(base["legs"][0])
        leg["tendons"] = [
            dict(t, offset=route["offset"], tip_offset=route["tip_offset"], helix_turns=route["helix_turns"])
            for t in leg["tendons"]
        ]
        rods[key] = Rod.from_config(RobotConfig.from_dict(dict(base, legs=[leg], gravity=route["gravity"])))
    return rods


@pytest.mark.skipif(not TILL.exists(), reason="Till's reference tips not recorded")
def test_single_rod_matches_till_tendon_variants():
    """config/robots/till_helical.yaml (its discretisation) against John Till's program (his
    parameters) to 1e-6 of L in every case of the reference. The weight is integrated over the
    distal part with the quadrature's own polynomial, so it converges with the Gauss points as the
    tendon terms do (docs/robots.md has the convergence table); without gravity (his closed-form
    case) the tips agree to rounding, which checks the tendon physics on its own."""
    data = json.loads(TILL.read_text())
    par = data["his_parameters"]
    L = par["L_m"]
    cfg = RobotConfig.from_file(TILL_ROBOT)
    (leg,) = cfg.leg_specs()
    assert (leg.length, leg.rod_radius, leg.youngs_modulus, leg.density) == (
        L,
        par["rad_m"],
        par["E_pa"],
        par["rho_kg_m3"],
    )
    assert leg.youngs_modulus / (2 * (1 + leg.poisson_ratio)) == par["G_pa"]
    assert list(cfg.gravity) == par["g_m_s2"]
    assert all(t.offset == par["offset_m"] and t.helix_turns == 1.0 for t in leg.tendons)
    rods = _till_rods(data)
    worst = 0.0
    for name, case in data["cases"].items():
        route = data["routings"][case["routing"]]
        sol = rods[case["routing"]].solve(case["tensions_n"])
        assert sol.converged, name
        err = float(np.linalg.norm(sol.tip_position - np.asarray(case["tip_m"])))
        worst = max(worst, err)
        assert err <= 1e-6 * L, (name, err)
        if not any(route["gravity"]):
            assert err <= 1e-10 * L, (name, err)
    assert worst > 0.0
