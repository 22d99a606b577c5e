"""Validation of the single GVS rod (pcr_core.Rod) against closed forms and classic benchmarks.

Real solver throughout. SI units; the rod is clamped at the origin with its tangent along +z.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcr_core import PCRInputError, Rod
from pcr_core.strain_basis import STRAIN_MODES

L, R_ROD, E, NU, D = 0.3, 0.03, 1e6, 0.5, 0.02
EI = E * math.pi * R_ROD**4 / 4.0
EA = E * math.pi * R_ROD**2

PAPER_ORDERS = {"bend_x": 0, "bend_y": 0, "elongation": 0}
HIGH_ORDERS = {m: 6 for m in STRAIN_MODES}
#: bases holding constants: the paper's, the Rod default, a high order
BASES = {"paper": PAPER_ORDERS, "default": None, "high": HIGH_ORDERS}

#: Bisshopp & Drucker (1945): alpha = P L^2 / (E I) -> (tip deflection / L, axial shortening / L)
BISSHOPP_DRUCKER = {
    1: (0.30172, 0.05643),
    2: (0.49346, 0.16064),
    5: (0.71379, 0.38763),
    10: (0.81061, 0.55500),
}


def all_modes(order: int) -> dict:
    return {m: order for m in STRAIN_MODES}


def stiffen_axial(rod: Rod, factor: float = 1e6) -> Rod:
    """Make G A and E A ``factor`` times larger (inextensible, unshearable limit)."""
    rod.model.scale_section(shear=factor, axial=factor)
    return rod


def strain_field(rod: Rod, q) -> np.ndarray:
    """xi - xi* at the quadrature points (P, 6)."""
    return np.einsum("pan,n->pa", rod.model.phi, q)


def one_tendon_tip(T: float, angle_deg: float = 0.0) -> np.ndarray:
    kappa, eps = T * D / EI, -T / EA
    rho = (1.0 + eps) / kappa
    radial = rho * (1.0 - math.cos(kappa * L))
    a = math.radians(angle_deg)
    return np.array([radial * math.cos(a), radial * math.sin(a), rho * math.sin(kappa * L)])


def test_closed_form_reference_values():
    """The closed form itself: the numbers quoted in the issue and the design note."""
    assert EI == pytest.approx(0.636173, rel=1e-6)
    assert EA == pytest.approx(2827.43, abs=0.005)
    np.testing.assert_allclose(one_tendon_tip(10.0), [0.014087, 0.0, 0.298496], atol=1e-6)


@pytest.mark.parametrize("basis", list(BASES))
def test_one_tendon_constant_curvature(basis):
    rod = Rod(orders=BASES[basis])
    sol = rod.solve(tensions=(10.0, 0.0, 0.0))
    assert sol.converged
    np.testing.assert_allclose(sol.tip_position, one_tendon_tip(10.0), atol=1e-6)
    # the strain field is constant: bend about body y (toward tendon 0 at body x) and stretch only
    xi = strain_field(rod, sol.q)
    expected = np.array([0.0, 10.0 * D / EI, 0.0, 0.0, 0.0, -10.0 / EA])
    np.testing.assert_allclose(xi, np.broadcast_to(expected, xi.shape), atol=1e-10)
    # the tip tangent turned by kappa L about world y
    th = 10.0 * D / EI * L
    np.testing.assert_allclose(sol.tip_rotation[:, 2], [math.sin(th), 0.0, math.cos(th)], atol=1e-9)


@pytest.mark.parametrize("k", [1, 2])
def test_tendons_bend_toward_their_own_angle(k):
    rod = Rod()
    T = [0.0, 0.0, 0.0]
    T[k] = 10.0
    sol = rod.solve(tensions=T)
    assert sol.converged
    np.testing.assert_allclose(sol.tip_position, one_tendon_tip(10.0, 120.0 * k), atol=1e-6)
    xi = strain_field(rod, sol.q)
    assert np.ptp(xi, axis=0).max() < 1e-10


def test_three_equal_tendons_compress_without_bending():
    rod = Rod()
    sol = rod.solve(tensions=(4.0, 4.0, 4.0))
    np.testing.assert_allclose(sol.tip_position, [0.0, 0.0, L * (1.0 - 12.0 / EA)], atol=1e-12)
    np.testing.assert_allclose(sol.tip_rotation, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("stiff", [False, True], ids=["EA finite", "EA x 1e6"])
def test_pure_tip_moment_quarter_circle(stiff):
    """M L / (E I) = pi / 2 bends the rod into a quarter circle: tip at (2L/pi, 0, 2L/pi).

    A pure moment produces no axial force, so the result is the inextensible closed form even with
    the finite E A; the stiffened rod checks the inextensible limit itself.
    """
    rod = Rod()
    if stiff:
        stiffen_axial(rod)
    sol = rod.solve(tip_moment=(0.0, math.pi / 2 * EI / L, 0.0))
    assert sol.converged
    np.testing.assert_allclose(sol.tip_position, [2 * L / math.pi, 0.0, 2 * L / math.pi], atol=1e-9)
    # tip tangent along +x (turned by pi/2 about y)
    np.testing.assert_allclose(sol.tip_rotation[:, 2], [1.0, 0.0, 0.0], atol=1e-9)
    xi = strain_field(rod, sol.q)
    np.testing.assert_allclose(xi[:, 1], math.pi / (2 * L), rtol=1e-9)


@pytest.fixture(scope="module")
def stiff_rod_order4():
    return stiffen_axial(Rod(orders=all_modes(4)))


@pytest.mark.parametrize("alpha", sorted(BISSHOPP_DRUCKER))
def test_bisshopp_drucker_cantilever(alpha, stiff_rod_order4):
    """Large deflection under a perpendicular dead tip load, converged order, within 0.2 %."""
    P = alpha * EI / L**2
    sol = stiff_rod_order4.solve(tip_force=(P, 0.0, 0.0))
    assert sol.converged
    deflection, shortening = sol.tip_position[0] / L, (L - sol.tip_position[2]) / L
    ref_d, ref_s = BISSHOPP_DRUCKER[alpha]
    assert deflection == pytest.approx(ref_d, rel=2e-3)
    assert shortening == pytest.approx(ref_s, rel=2e-3)
    assert abs(sol.tip_position[1]) < 1e-12


def test_bisshopp_drucker_default_rod_orders():
    """The Rod's default basis is also converged to 0.2 % over the whole table."""
    rod = stiffen_axial(Rod())
    for alpha, (ref_d, ref_s) in BISSHOPP_DRUCKER.items():
        sol = rod.solve(tip_force=(alpha * EI / L**2, 0.0, 0.0))
        assert sol.tip_position[0] / L == pytest.approx(ref_d, rel=2e-3)
        assert (L - sol.tip_position[2]) / L == pytest.approx(ref_s, rel=2e-3)


def test_bisshopp_drucker_error_decreases_with_order():
    """alpha = 1: order 0 (constant strain) is poor (0.2319), higher orders converge."""
    P = EI / L**2
    errors = []
    deflections = []
    for order in range(5):
        sol = stiffen_axial(Rod(orders=all_modes(order))).solve(tip_force=(P, 0.0, 0.0))
        assert sol.converged
        deflections.append(sol.tip_position[0] / L)
        errors.append(abs(deflections[-1] - BISSHOPP_DRUCKER[1][0]))
    assert deflections[0] == pytest.approx(0.2319, abs=5e-4)
    assert deflections[1] == pytest.approx(0.3017, abs=1e-3)
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 1e-4 * BISSHOPP_DRUCKER[1][0]


def test_tip_force_along_axis_compresses_linearly():
    rod = Rod()
    sol = rod.solve(tip_force=(0.0, 0.0, -5.0))
    np.testing.assert_allclose(sol.tip_position, [0.0, 0.0, L * (1.0 - 5.0 / EA)], atol=1e-12)


def _assert_residual_jacobian_matches_finite_differences(rod, q, args, h=1e-6):
    """The Newton Jacobian of ``rod.residual`` at q (tendon tensions, tip force, tip moment ``args``)
    against central differences with step h, within 1e-7 of its largest entry."""
    _, jac = rod.residual(q, *args)
    fd = np.empty_like(jac)
    for j in range(q.size):
        e = np.zeros_like(q)
        e[j] = h
        fd[:, j] = (rod.residual(q + e, *args)[0] - rod.residual(q - e, *args)[0]) / (2 * h)
    np.testing.assert_allclose(jac, fd, atol=1e-7 * np.abs(jac).max())


def test_rod_jacobian_matches_finite_differences():
    rod = Rod(orders={"bend_x": 2, "bend_y": 3, "torsion": 1, "shear_x": 1, "shear_y": 2, "elongation": 1})
    rng = np.random.default_rng(3)
    q = rng.normal(0.0, 0.3, rod.model.dof)
    args = ((6.0, 2.0, 0.5), (0.4, -0.3, -1.0), (0.01, -0.02, 0.005))
    _assert_residual_jacobian_matches_finite_differences(rod, q, args)


def test_warm_start_reaches_same_equilibrium():
    rod = Rod()
    first = rod.solve(tensions=(5.0, 1.0, 0.0), tip_force=(0.2, 0.0, 0.0))
    cold = rod.solve(tensions=(5.5, 1.0, 0.2), tip_force=(0.2, 0.0, 0.0))
    warm = rod.solve(tensions=(5.5, 1.0, 0.2), tip_force=(0.2, 0.0, 0.0), guess=first)
    assert warm.converged and warm.iterations <= cold.iterations
    np.testing.assert_allclose(warm.tip_position, cold.tip_position, atol=1e-10)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(tensions=(1.0, float("nan"), 0.0)),
        dict(tensions=(1.0, 2.0)),
        dict(tensions=(-1.0, 0.0, 0.0)),
        dict(tip_force=(0.0, float("inf"), 0.0)),
        dict(tip_moment=(0.0, 0.0)),
    ],
)
def test_rod_bad_input_raises(kwargs):
    with pytest.raises(PCRInputError):
        Rod().solve(**kwargs)


def test_backbone_ends():
    rod = Rod()
    sol = rod.solve(tensions=(8.0, 0.0, 3.0))
    pts = rod.backbone(sol, n_points=15)
    assert pts.shape == (15, 3)
    np.testing.assert_allclose(pts[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(pts[-1], sol.tip_position, atol=1e-12)


def test_galerkin_form_matches_sorosim_tip_projection():
    """Our internal-wrench (Galerkin) residual and SoRoSim's K q = J(L)^T F_tip agree up to the
    quadrature error: at our equilibrium the SoRoSim residual shrinks as Gauss points are added."""
    f = np.array([5 * EI / L**2, 0.0, -3.0])  # N, world frame
    m = np.array([0.0, 0.2, 0.05])  # N m, world frame
    mismatch = []
    for n_gauss in (5, 8, 12):
        rod = Rod(orders=all_modes(2), n_gauss=n_gauss)
        sol = rod.solve(tip_force=f, tip_moment=m)
        assert sol.converged
        g, J = rod.model.kinematics(sol.q, np.eye(4))
        R = g[-1, :3, :3]
        generalised = J[-1].T @ np.concatenate([R.T @ m, R.T @ f])  # body-frame tip wrench
        Kq = rod.model.K @ sol.q
        mismatch.append(np.abs(Kq - generalised).max() / np.abs(Kq).max())
    assert mismatch[0] < 1e-3 and all(b < 0.5 * a for a, b in zip(mismatch, mismatch[1:])), mismatch


def test_self_weight_cantilever_matches_timoshenko():
    """Horizontal cantilever under its own weight, small deflection (2e-6 L): the weight is
    integrated over the distal part on the grid's interpolating polynomial, exact for this case's
    polynomial strains, so five Gauss points give w L^4/(8 EI) + w L^2/(2 GA) to the solve's
    tolerance (the former lumped weight, a second-order scheme, was 1.8 % off at 5 points)."""
    rho, L, r, E = 10.0, 0.3, 0.03, 1e6
    A, I, G = np.pi * r * r, np.pi * r**4 / 4, E / 3.0
    g = 9.81e-3
    w = rho * A * g
    ref = w * L**4 / (8 * E * I) + w * L**2 / (2 * G * A)
    orders = {"bend_x": 4, "bend_y": 4, "torsion": 2, "shear_x": 2, "shear_y": 2, "elongation": 2}
    for ng in (5, 12, 40):
        sol = Rod(density=rho, gravity=(-g, 0.0, 0.0), orders=orders, n_gauss=ng).solve(tol=1e-13)
        assert sol.converged
        assert abs(-sol.tip_position[0] - ref) <= 1e-10 * ref, (ng, sol.tip_position[0], ref)


def _lumped_weight(rod: Rod, gravity) -> None:
    """The former scheme, as the reference it converges from: point m's weight rho A L W_m g at
    point m, section k carrying the points beyond it and half of its own."""
    m = rod.model
    mat = m.material
    m.weights = np.ascontiguousarray((mat.density * mat.area * m.length * m.W)[:, None] * np.asarray(gravity))
    idx = np.arange(m.X.size)
    m.distal = np.ascontiguousarray((idx[None, :] > idx[:, None]) + 0.5 * np.eye(m.X.size))


def test_lumped_weight_converges_to_the_integrated_weight():
    """A heavy cantilever (tip 6 % of L down, bent by a tendon too): with the integrated weight the
    tip at 10 Gauss points is within 1e-7 L of the 80-point one (what is left converges at the
    kinematics' fourth order); the former lumped weight is 1e-5 L off even at 40 points, and its
    distance to the integrated weight at the same points shrinks at second order."""
    rho, g = 400.0, (-9.81, 0.0, 0.0)
    orders = all_modes(5)

    def tip(ng, lumped):
        rod = Rod(density=rho, gravity=g, orders=orders, n_gauss=ng)
        if lumped:
            _lumped_weight(rod, g)
        sol = rod.solve(tensions=(0.0, 2.0, 0.0))
        assert sol.converged
        return sol.tip_position

    ref = tip(80, False)
    assert -ref[0] > 0.05 * L
    np.testing.assert_allclose(tip(10, False), ref, atol=1e-7 * L)
    gaps = [np.linalg.norm(tip(ng, True) - tip(ng, False)) for ng in (10, 20, 40)]
    assert gaps[2] > 1e-5 * L
    assert 3.0 < gaps[0] / gaps[1] < 5.0 and 3.0 < gaps[1] / gaps[2] < 5.0, gaps


def test_rod_weight_jacobian_matches_finite_differences():
    """The weight's derivative in the Newton Jacobian is exact (finite differences)."""
    rod = Rod(density=400.0, gravity=(3.0, -9.81, 2.0), orders=all_modes(3), n_gauss=8)
    rng = np.random.default_rng(4)
    q = rng.normal(0.0, 0.3, rod.model.dof)
    args = ((2.0, 0.5, 1.0), (0.1, 0.0, -0.2), (0.0, 0.01, 0.0))
    _assert_residual_jacobian_matches_finite_differences(rod, q, args)


def test_rod_from_config_is_the_single_robot_in_its_leg_frame():
    """Rod.from_config: a platform: false file's rod; gravity and tip loads enter in the leg's frame
    (a leg at base_angle_deg 90 under gravity along -y is the leg at 0 under gravity along -x)."""
    from pcr_core.config import RobotConfig

    def single(angle, gravity):
        tendons = [{"angle_deg": 0.0}, {"angle_deg": 180.0}]
        leg = {"base_angle_deg": angle, "base_radius": 0.0, "tendons": tendons}
        cfg = {"platform": False, "legs": [leg], "gravity": gravity, "platform_mass": 0.01, "density": 200.0}
        return Rod.from_config(RobotConfig.from_dict(cfg))

    a = single(0.0, [-9.81, 0.0, 0.0]).solve((1.0, 0.0))
    b = single(90.0, [0.0, -9.81, 0.0]).solve((1.0, 0.0))
    assert a.converged and b.converged and a.tip_position[0] < -1e-3
    np.testing.assert_allclose(b.tip_position, a.tip_position, atol=1e-14)
    with pytest.raises(PCRInputError, match="platform: false"):
        Rod.from_config(RobotConfig.from_preset("accurate"))
