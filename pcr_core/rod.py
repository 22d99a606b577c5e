"""One Cosserat rod in the GVS formulation: kinematics, stiffness and generalised loads.

Frames and units: SI (m, N, Pa). The rod's body frame has z along the centreline; at the base it
coincides with the frame ``g0`` (4x4). Strains ``xi = Phi(X) q + xi*`` (see
:mod:`pcr_core.strain_basis`). Forward kinematics is SoRoSim's 4th-order Zanna-Magnus scheme on
the quadrature grid, giving the pose ``g`` and body Jacobian ``J`` (``delta g = g hat(J delta q)``)
at every quadrature point.

Equilibrium is the Galerkin projection of the internal wrench balance::

    r(q) = K q - L sum_k W_k Phi_k^T F(X_k) = 0

where ``F(X)`` is the body-frame wrench that the loads distal to section X apply to it (tendons,
a world-frame dead tip wrench, the rod's weight). In the continuum limit this equals SoRoSim's
``B u + J(L)^T F_tip``; in this form its derivative in q needs only the first-order Jacobians, so
the Newton Jacobian is exact. The weight's part of F(X_k) is integrated over the distal rod on the
grid's own interpolating polynomial (:func:`distal_integration`: spectral, like the Gauss rule, and
exact for polynomial shapes), so it converges with the quadrature as the other terms do. The
kernels are compiled with numba (cached on disk); :func:`rod_newton` is one rod's whole solve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.polynomial import legendre

from pcr_core.block_solve import lu_factor, lu_solve
from pcr_core.errors import ConvergenceError, PCRInputError
from pcr_core.lie import cross_cols_add, exp_tangent_into, mm_into
from pcr_core.newton import ARMIJO, FINAL_STEP_NORM, MAX_HALVINGS, max_abs_scaled
from pcr_core.scratch import cube, matrix, vector
from pcr_core.strain_basis import XI_REF, StrainBasis, quadrature
from pcr_core.tendon_actuation import tendon_section

_C1 = 0.5 - np.sqrt(3.0) / 6.0
_C2 = 0.5 + np.sqrt(3.0) / 6.0
_ZANNA = np.sqrt(3.0) / 12.0


@dataclass(frozen=True)
class Material:
    """Linear elastic material and solid circular section."""

    radius: float = 0.03  # m
    youngs_modulus: float = 1e6  # Pa
    poisson_ratio: float = 0.5
    density: float = 1000.0  # kg/m^3

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def area(self) -> float:
        return np.pi * self.radius**2

    @property
    def second_moment(self) -> float:
        return np.pi * self.radius**4 / 4.0

    def sigma(self) -> np.ndarray:
        """Sigma = diag(EI, EI, G Ix, GA, GA, EA) for xi = [kappa; nu] (no shear factor)."""
        E, G, A, I = self.youngs_modulus, self.shear_modulus, self.area, self.second_moment
        return np.diag([E * I, E * I, G * 2.0 * I, G * A, G * A, E * A])


def tendon_offsets(offset: float, angles_deg) -> np.ndarray:
    """Body-frame offsets (nt, 3) of straight tendons at angle psi_k from body x about body z."""
    psi = np.deg2rad(np.asarray(angles_deg, dtype=float))
    return np.stack([offset * np.cos(psi), offset * np.sin(psi), np.zeros_like(psi)], axis=-1)


def tendon_paths(X, length: float, angle_deg, offset, tip_offset=None, helix_turns=0.0) -> np.ndarray:
    """Tendon paths at normalised positions X (P,): (P, nt, 6) = [d, d'] (body frame, m and m/m).

    Tendon j: radius ``rho(s) = offset + (tip_offset - offset) s / L`` at angle
    ``psi(s) = angle_deg + 2 pi helix_turns s / L`` (s = X L), ``d = rho (cos psi, sin psi, 0)``,
    ``d' = rho' (cos psi, sin psi, 0) + rho psi' (-sin psi, cos psi, 0)``. Arguments broadcast over
    the tendons (nt,). A straight tendon (tip_offset = offset, no turns) has d' = 0 exactly."""
    X = np.asarray(X, dtype=float)[:, None]
    psi0 = np.deg2rad(np.atleast_1d(np.asarray(angle_deg, dtype=float)))[None, :]
    rho0 = np.broadcast_to(np.asarray(offset, dtype=float), psi0.shape[1:])[None, :]
    rho1 = (
        rho0
        if tip_offset is None
        else np.broadcast_to(np.asarray(tip_offset, float), psi0.shape[1:])[None, :]
    )
    turns = np.broadcast_to(np.asarray(helix_turns, dtype=float), psi0.shape[1:])[None, :]
    L = float(length)
    psi = psi0 + 2.0 * np.pi * turns * X
    drho = rho1 - rho0
    rho = rho0 + drho * X
    c, s = np.cos(psi), np.sin(psi)
    dpsi = 2.0 * np.pi * turns / L
    out = np.zeros(X.shape[:1] + psi0.shape[1:] + (6,))
    out[..., 0], out[..., 1] = rho * c, rho * s
    out[..., 3] = drho / L * c - rho * dpsi * s
    out[..., 4] = drho / L * s + rho * dpsi * c
    return out


def basis_rows(*phis) -> np.ndarray:
    """The strain row of each basis column (n,) int64: the one row of xi that column j of every
    given basis array (..., 6, n) can make non-zero (its strain mode), or -1 where there are several
    (any row; what :func:`_strain_into` then sums in full)."""
    nz = np.zeros(np.shape(phis[0])[-2:], dtype=bool)
    for phi in phis:
        nz |= np.any(np.asarray(phi) != 0.0, axis=tuple(range(np.ndim(phi) - 2)))
    return np.where(nz.sum(axis=0) == 1, nz.argmax(axis=0), -1).astype(np.int64)


@njit(cache=True)
def _strain_into(phi_k, q, xi, rows):
    """xi = Phi_k q + xi* for Phi_k (6, n), summed column by column; a column j with one strain row
    ``rows[j]`` (:func:`basis_rows`; -1: any) adds its one product there. The same numbers as the
    full sum (the other rows' terms are zeros), with a sixth of the products for the Legendre basis
    (one mode per column)."""
    for a in range(6):
        xi[a] = XI_REF[a]
    for j in range(q.size):
        r, qj = rows[j], q[j]
        if r >= 0:
            xi[r] += phi_k[r, j] * qj
        else:
            for a in range(6):
                xi[a] += phi_k[a, j] * qj


@njit(cache=True)
def rod_workspace(n, P, nt):
    """Scratch arrays of one rod's equations (allocated once per solve, reused by every
    evaluation): poses g (P, 4, 4), body Jacobians J (P, 6, n), kinematics, section and weight
    scratch (J zeroed); views of one buffer (:mod:`pcr_core.scratch`); last, the strain row of each
    basis column (-1: unknown; a caller that knows the basis writes :func:`basis_rows` there)."""
    buf = np.empty(P * (16 + 9 * n) + 24 * n + 6 * nt + 304)
    g, o = cube(buf, 0, P, 4, 4)
    J, o = cube(buf, o, P, 6, n)
    xi1, o = vector(buf, o, 6)
    xi2, o = vector(buf, o, 6)
    omega, o = vector(buf, o, 6)
    E, o = matrix(buf, o, 4, 4)
    T, o = matrix(buf, o, 6, 6)
    work, o = cube(buf, o, 4, 6, 6)
    Z, o = matrix(buf, o, 6, n)
    A, o = matrix(buf, o, 6, n)
    fxC, o = matrix(buf, o, 3, n)
    xi, o = vector(buf, o, 6)
    F, o = vector(buf, o, 6)
    dFxi, o = matrix(buf, o, 6, 6)
    phia, o = matrix(buf, o, nt, 6)
    dF, o = matrix(buf, o, 6, n)
    dFf, o = matrix(buf, o, 6, 3)
    mom, o = vector(buf, o, 3)
    m_b, o = vector(buf, o, 3)
    f_b, o = vector(buf, o, 3)
    rv, o = vector(buf, o, 3)
    wvel, o = cube(buf, o, P, 3, n)
    wS, o = matrix(buf, o, 3, n)
    wvec, o = matrix(buf, o, 4, 3)
    assert o == buf.size
    J[:] = 0.0
    rows = np.full(n, -1, np.int64)  # the basis' strain rows (basis_rows; -1: none known, full sums)
    return (
        g,
        J,
        xi1,
        xi2,
        omega,
        E,
        T,
        work,
        Z,
        A,
        fxC,
        xi,
        F,
        dFxi,
        phia,
        dF,
        dFf,
        mom,
        m_b,
        f_b,
        rv,
        wvel,
        wS,
        wvec,
        rows,
    )


@njit(cache=True)
def rod_outputs(n, nt):
    """Output arrays of :func:`rod_equations_into`: r (n,), dr/dq (n, n), dr/dforce (n, 3),
    dr/dtensions (n, nt), tip position (3,), tip rotation (3, 3), world tip-velocity Jacobian (3, n),
    dr/dmoment (n, 3), world tip angular-velocity Jacobian (3, n) (the last two zeroed); views of one
    buffer."""
    buf = np.empty(n * (n + nt + 13) + 12)
    r, o = vector(buf, 0, n)
    jqq, o = matrix(buf, o, n, n)
    jqf, o = matrix(buf, o, n, 3)
    jqt, o = matrix(buf, o, n, nt)
    p_tip, o = vector(buf, o, 3)
    R_tip, o = matrix(buf, o, 3, 3)
    C_tip, o = matrix(buf, o, 3, n)
    jqm, o = matrix(buf, o, n, 3)
    C_rot, o = matrix(buf, o, 3, n)
    assert o == buf.size
    jqm[:] = 0.0
    C_rot[:] = 0.0
    return r, jqq, jqf, jqt, p_tip, R_tip, C_tip, jqm, C_rot


@njit(cache=True)
def rod_kinematics_into(q, g0, h, phi1, phi2, jacobian, ws):
    """4th-order Zanna-Magnus forward kinematics of one rod, into the workspace ``ws``
    (:func:`rod_workspace`): poses g = ws[0] (I+1, 4, 4) and body Jacobians J = ws[1] (I+1, 6, n)
    (written only with ``jacobian``).

    q (n,) strain coordinates; g0 (4, 4) base pose; h (I,) interval lengths (m); phi1, phi2
    (I, 6, n) the basis at the two collocation points of each interval.
    """
    g, J, xi1, xi2, omega, E, T, work, Z, A = (
        ws[0],
        ws[1],
        ws[2],
        ws[3],
        ws[4],
        ws[5],
        ws[6],
        ws[7],
        ws[8],
        ws[9],
    )
    rows = ws[24]
    n = q.size
    P = h.size + 1
    for i in range(4):
        for j in range(4):
            g[0, i, j] = g0[i, j]
    if jacobian:
        for i in range(6):
            for j in range(n):
                J[0, i, j] = 0.0
    for k in range(P - 1):
        hk = h[k]
        c2 = _ZANNA * hk * hk
        _strain_into(phi1[k], q, xi1, rows)
        _strain_into(phi2[k], q, xi2, rows)
        # Omega = h/2 (xi1 + xi2) + c h^2 ad(xi1) xi2
        for i in range(3):
            i1, i2 = (i + 1) % 3, (i + 2) % 3
            omega[i] = 0.5 * hk * (xi1[i] + xi2[i]) + c2 * (xi1[i1] * xi2[i2] - xi1[i2] * xi2[i1])
            omega[3 + i] = 0.5 * hk * (xi1[3 + i] + xi2[3 + i]) + c2 * (
                xi1[3 + i1] * xi2[i2] - xi1[3 + i2] * xi2[i1] + xi1[i1] * xi2[3 + i2] - xi1[i2] * xi2[3 + i1]
            )
        exp_tangent_into(omega, E, T, work, jacobian)
        mm_into(g[k], E, g[k + 1])
        if not jacobian:
            continue
        # Z = dOmega/dq = h/2 (Phi1 + Phi2) + c h^2 (ad(xi1) Phi2 - ad(xi2) Phi1), column by column
        p1, p2 = phi1[k], phi2[k]
        for j in range(n):
            for i in range(3):
                i1, i2 = (i + 1) % 3, (i + 2) % 3
                Z[i, j] = 0.5 * hk * (p1[i, j] + p2[i, j]) + c2 * (
                    xi1[i1] * p2[i2, j] - xi1[i2] * p2[i1, j] - xi2[i1] * p1[i2, j] + xi2[i2] * p1[i1, j]
                )
                Z[3 + i, j] = 0.5 * hk * (p1[3 + i, j] + p2[3 + i, j]) + c2 * (
                    xi1[3 + i1] * p2[i2, j]
                    - xi1[3 + i2] * p2[i1, j]
                    + xi1[i1] * p2[3 + i2, j]
                    - xi1[i2] * p2[3 + i1, j]
                    - xi2[3 + i1] * p1[i2, j]
                    + xi2[3 + i2] * p1[i1, j]
                    - xi2[i1] * p1[3 + i2, j]
                    + xi2[i2] * p1[3 + i1, j]
                )
        mm_into(T, Z, A)
        # J_{k+1} = Ad(E)^-1 (T Z + J_k),  Ad(E)^-1 = [[R^T, 0], [-R^T skew(p), R^T]]
        px, py, pz = E[0, 3], E[1, 3], E[2, 3]
        for j in range(n):
            a0, a1, a2 = A[0, j] + J[k, 0, j], A[1, j] + J[k, 1, j], A[2, j] + J[k, 2, j]
            b0 = A[3, j] + J[k, 3, j] - (py * a2 - pz * a1)
            b1 = A[4, j] + J[k, 4, j] - (pz * a0 - px * a2)
            b2 = A[5, j] + J[k, 5, j] - (px * a1 - py * a0)
            for i in range(3):
                J[k + 1, i, j] = E[0, i] * a0 + E[1, i] * a1 + E[2, i] * a2
                J[k + 1, 3 + i, j] = E[0, i] * b0 + E[1, i] * b1 + E[2, i] * b2


@njit(cache=True)
def rod_kinematics(q, g0, h, phi1, phi2, jacobian):
    """Poses g (I+1, 4, 4) and body Jacobians J (I+1, 6, n) (zeros unless ``jacobian``) of one rod;
    see :func:`rod_kinematics_into` (this allocating form is for the Python API and plots)."""
    ws = rod_workspace(q.size, h.size + 1, 1)
    rod_kinematics_into(q, g0, h, phi1, phi2, jacobian, ws)
    return ws[0], ws[1]


@njit(cache=True)
def _rotate_T(R, v, out):
    """out = R^T v."""
    for i in range(3):
        out[i] = R[0, i] * v[0] + R[1, i] * v[1] + R[2, i] * v[2]


@njit(cache=True)
def rod_equations(
    q, g0, h, phi1, phi2, phi, phiW, K, offsets, tensions, force, moment, weights, distal, derivatives=True
):
    """Allocating form of :func:`rod_equations_into` (with the tip-moment derivatives): returns its
    outputs (r, dr/dq, dr/dforce, dr/dtensions, tip position, tip rotation, world tip-velocity
    Jacobian, dr/dmoment, world tip angular-velocity Jacobian)."""
    n, nt = q.size, offsets.shape[1]
    out = rod_outputs(n, nt)
    rod_equations_into(
        q,
        g0,
        h,
        phi1,
        phi2,
        phi,
        phiW,
        K,
        offsets,
        tensions,
        force,
        moment,
        weights,
        distal,
        derivatives,
        derivatives,
        rod_workspace(n, h.size + 1, nt),
        out,
    )
    return out


@njit(cache=True)
def rod_equations_into(
    q,
    g0,
    h,
    phi1,
    phi2,
    phi,
    phiW,
    K,
    offsets,
    tensions,
    force,
    moment,
    weights,
    distal,
    derivatives,
    moment_derivatives,
    ws,
    out,
):
    """Residual of one rod's equilibrium and its derivatives, into ``out`` (:func:`rod_outputs`),
    with the scratch ``ws`` (:func:`rod_workspace`); no allocation.

    Tendons: ``offsets`` (P, nt, 6) their paths [d, d'] at the quadrature points (:func:`tendon_paths`).
    Loads: tendon tensions (nt,) N; a world-frame dead wrench ``force``, ``moment`` (3,) at the tip;
    the distributed weight, ``weights`` (P, 3) N: L times the weight per unit length at each grid
    point (zeros for none), integrated over the part distal to section k with the weights
    ``distal[k, m]`` (:func:`distal_integration`): force sum_m distal[k, m] weights[m], moment
    sum_m distal[k, m] (p_m - p_k) x weights[m] (world frame, about the section's centre p_k).

    out = (r (n,), dr/dq (n, n), dr/dforce (n, 3), dr/dtensions (n, nt), tip position (3,),
    tip rotation (3, 3), world tip-velocity Jacobian R_tip J_v,tip (3, n), dr/dmoment (n, 3), world
    tip angular-velocity Jacobian R_tip J_w,tip (3, n); delta omega_tip = R_tip J_w,tip delta q).
    Without ``derivatives`` only r and the tip pose are computed (the derivative outputs are zeros);
    the last two are written only with ``derivatives`` and ``moment_derivatives`` (a clamped tip's
    joint needs them; a spherical joint carries no moment), else left as they are.
    """
    n = q.size
    nt = offsets.shape[1]
    rod_kinematics_into(q, g0, h, phi1, phi2, derivatives, ws)
    g, J = ws[0], ws[1]
    fxC, xi, F, dFxi, phia, dF, dFf = ws[10], ws[11], ws[12], ws[13], ws[14], ws[15], ws[16]
    mom, m_b, f_b, rv = ws[17], ws[18], ws[19], ws[20]
    r, jqq, jqf, jqt, p_tip, R_tip, C_tip, jqm, C_rot = out
    P = g.shape[0]
    wrench = derivatives and moment_derivatives
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += K[i, j] * q[j]
            jqq[i, j] = K[i, j] if derivatives else 0.0
        r[i] = acc
        for j in range(3):
            jqf[i, j] = 0.0
        for j in range(nt):
            jqt[i, j] = 0.0
    for i in range(3):
        p_tip[i] = g[P - 1, i, 3]
        for j in range(3):
            R_tip[i, j] = g[P - 1, i, j]
        for j in range(n):
            C_tip[i, j] = 0.0
            fxC[i, j] = 0.0
    if derivatives:
        mm_into(R_tip, J[P - 1, 3:], C_tip)
        cross_cols_add(force, C_tip, fxC, 1.0)
    if wrench:
        mm_into(R_tip, J[P - 1, :3], C_rot)
        for i in range(n):
            for j in range(3):
                jqm[i, j] = 0.0
    has_weight = False
    for m in range(P):
        if weights[m, 0] != 0.0 or weights[m, 1] != 0.0 or weights[m, 2] != 0.0:
            has_weight = True
    wvel, wS, wvec = ws[21], ws[22], ws[23]
    if has_weight and derivatives:
        _weight_velocities(g, J, weights, wvel)
    for k in range(1, P - 1):  # the end points carry no quadrature weight
        wk = phiW[k]  # (n, 6) = L W_k Phi_k^T
        R = g[k, :3, :3]
        Jw, Jv = J[k, :3], J[k, 3:]
        # tendons (local in the strain)
        for a in range(6):
            F[a] = 0.0
            for b in range(6):
                dFxi[a, b] = 0.0
        _strain_into(phi[k], q, xi, ws[24])
        tendon_section(xi, offsets[k], tensions, F, dFxi, phia)
        # dead tip wrench: F = [R^T (r x f + m); R^T f], r = p_tip - p_k
        for i in range(3):
            rv[i] = p_tip[i] - g[k, i, 3]
        mom[0] = rv[1] * force[2] - rv[2] * force[1] + moment[0]
        mom[1] = rv[2] * force[0] - rv[0] * force[2] + moment[1]
        mom[2] = rv[0] * force[1] - rv[1] * force[0] + moment[2]
        _rotate_T(R, mom, m_b)
        _rotate_T(R, force, f_b)
        for i in range(3):
            F[i] += m_b[i]
            F[3 + i] += f_b[i]
        if not derivatives:
            if has_weight:
                _add_weight(k, g, J, weights, distal, wvel, F, dF, False, wS, wvec)
            for a in range(n):
                for c in range(6):
                    r[a] -= wk[a, c] * F[c]
            continue
        mm_into(dFxi, phi[k], dF)
        cross_cols_add(m_b, Jw, dF[:3], 1.0)
        cross_cols_add(f_b, Jv, dF[:3], 1.0)
        cross_cols_add(f_b, Jw, dF[3:], 1.0)
        for i in range(3):  # dF_top -= R^T (f x C_tip)
            for j in range(n):
                dF[i, j] -= R[0, i] * fxC[0, j] + R[1, i] * fxC[1, j] + R[2, i] * fxC[2, j]
        # dF/dforce = [R^T skew(r); R^T];  (R^T skew(r))_ij = (R[:, i] x r)_j
        for i in range(3):
            c0, c1, c2 = R[0, i], R[1, i], R[2, i]
            dFf[i, 0] = c1 * rv[2] - c2 * rv[1]
            dFf[i, 1] = c2 * rv[0] - c0 * rv[2]
            dFf[i, 2] = c0 * rv[1] - c1 * rv[0]
            for j in range(3):
                dFf[3 + i, j] = R[j, i]
        if has_weight:
            _add_weight(k, g, J, weights, distal, wvel, F, dF, True, wS, wvec)
        # project: r -= wk F, jqq -= wk dF, jqf -= wk dFf, jqt += wk phia^T
        for a in range(n):
            for c in range(6):
                w = wk[a, c]
                if w == 0.0:
                    continue
                r[a] -= w * F[c]
                for j in range(n):
                    jqq[a, j] -= w * dF[c, j]
                for j in range(3):
                    jqf[a, j] -= w * dFf[c, j]
                for j in range(nt):
                    jqt[a, j] += w * phia[j, c]
        if wrench:  # dF/dmoment = [R^T; 0]: jqm -= wk[:, :3] R^T
            for a in range(n):
                for c in range(3):
                    w = wk[a, c]
                    for j in range(3):
                        jqm[a, j] -= w * R[j, c]


@njit(cache=True)
def _weight_velocities(g, J, weights, out):
    """out[m] = weights[m] x dp_m/dq (3, n) at every grid point m (dp_m = R_m J_v,m, world)."""
    n = J.shape[2]
    for m in range(g.shape[0]):
        R, Jv, f = g[m, :3, :3], J[m, 3:], weights[m]
        for j in range(n):
            v0 = R[0, 0] * Jv[0, j] + R[0, 1] * Jv[1, j] + R[0, 2] * Jv[2, j]
            v1 = R[1, 0] * Jv[0, j] + R[1, 1] * Jv[1, j] + R[1, 2] * Jv[2, j]
            v2 = R[2, 0] * Jv[0, j] + R[2, 1] * Jv[1, j] + R[2, 2] * Jv[2, j]
            out[m, 0, j] = f[1] * v2 - f[2] * v1
            out[m, 1, j] = f[2] * v0 - f[0] * v2
            out[m, 2, j] = f[0] * v1 - f[1] * v0


@njit(cache=True)
def _add_weight(k, g, J, weights, distal, wvel, F, dF, derivatives, S, vec):
    """Add the internal wrench of the weight distal to section k, F += [R_k^T w; R_k^T G] with
    G = sum_m c_m f_m and w = sum_m c_m (p_m - p_k) x f_m (c_m = distal[k, m], f_m = weights[m]),
    and its exact q-derivative (``wvel`` from :func:`_weight_velocities`; scratch S (3, n), vec (4, 3))."""
    n = J.shape[2]
    P = g.shape[0]
    R = g[k, :3, :3]
    G, H, mg, fg = vec[0], vec[1], vec[2], vec[3]
    for i in range(3):
        G[i] = 0.0
        H[i] = 0.0
    if derivatives:
        for i in range(3):
            for j in range(n):
                S[i, j] = 0.0
    for m in range(P):
        c = distal[k, m]
        if c == 0.0:
            continue
        fm = weights[m]
        pm = g[m, :3, 3]
        G[0] += c * fm[0]
        G[1] += c * fm[1]
        G[2] += c * fm[2]
        H[0] += c * (pm[1] * fm[2] - pm[2] * fm[1])
        H[1] += c * (pm[2] * fm[0] - pm[0] * fm[2])
        H[2] += c * (pm[0] * fm[1] - pm[1] * fm[0])
        if derivatives:
            wm = wvel[m]
            for i in range(3):
                for j in range(n):
                    S[i, j] += c * wm[i, j]
    pk = g[k, :3, 3]
    w0 = H[0] - (pk[1] * G[2] - pk[2] * G[1])
    w1 = H[1] - (pk[2] * G[0] - pk[0] * G[2])
    w2 = H[2] - (pk[0] * G[1] - pk[1] * G[0])
    for i in range(3):
        mg[i] = R[0, i] * w0 + R[1, i] * w1 + R[2, i] * w2
        fg[i] = R[0, i] * G[0] + R[1, i] * G[1] + R[2, i] * G[2]
        F[i] += mg[i]
        F[3 + i] += fg[i]
    if not derivatives:
        return
    # d(R^T w) = R^T dw + (R^T w) x dtheta, dw = G x dp_k - sum_m c_m f_m x dp_m = G x dp_k - S;
    # d(R^T G) = (R^T G) x dtheta  (dtheta = J_w dq, body; dp_k = R J_v dq, world)
    Jw, Jv = J[k, :3], J[k, 3:]
    for j in range(n):
        v0 = R[0, 0] * Jv[0, j] + R[0, 1] * Jv[1, j] + R[0, 2] * Jv[2, j]
        v1 = R[1, 0] * Jv[0, j] + R[1, 1] * Jv[1, j] + R[1, 2] * Jv[2, j]
        v2 = R[2, 0] * Jv[0, j] + R[2, 1] * Jv[1, j] + R[2, 2] * Jv[2, j]
        u0 = G[1] * v2 - G[2] * v1 - S[0, j]
        u1 = G[2] * v0 - G[0] * v2 - S[1, j]
        u2 = G[0] * v1 - G[1] * v0 - S[2, j]
        t0, t1, t2 = Jw[0, j], Jw[1, j], Jw[2, j]
        for i in range(3):
            dF[i, j] += R[0, i] * u0 + R[1, i] * u1 + R[2, i] * u2
        dF[0, j] += mg[1] * t2 - mg[2] * t1
        dF[1, j] += mg[2] * t0 - mg[0] * t2
        dF[2, j] += mg[0] * t1 - mg[1] * t0
        dF[3, j] += fg[1] * t2 - fg[2] * t1
        dF[4, j] += fg[2] * t0 - fg[0] * t2
        dF[5, j] += fg[0] * t1 - fg[1] * t0


@njit(cache=True)
def _rods_serial(
    Q,
    G0,
    h,
    phi1,
    phi2,
    phi,
    phiW,
    K,
    offsets,
    Tn,
    Fo,
    Mo,
    weights,
    distal,
    r,
    jqq,
    jqf,
    jqt,
    pt,
    Rt,
    Ct,
    jqm,
    Cw,
):
    for i in range(Q.shape[0]):
        out = rod_equations(
            Q[i], G0[i], h, phi1, phi2, phi, phiW, K, offsets, Tn[i], Fo[i], Mo[i], weights, distal, True
        )
        r[i], jqq[i], jqf[i], jqt[i], pt[i], Rt[i], Ct[i], jqm[i], Cw[i] = out


@njit(cache=True)
def rod_newton(
    q,
    g0,
    h,
    phi1,
    phi2,
    phi,
    phiW,
    K,
    offsets,
    tensions,
    force,
    moment,
    weights,
    distal,
    scale,
    tol,
    max_iter,
):
    """Equilibrium of one rod (the arguments of :func:`rod_equations_into`) by damped Newton in one
    compiled call: Armijo backtracking on 0.5 |scale r|^2 with the constants of
    :mod:`pcr_core.newton`; a step taken from max |scale r| <= FINAL_STEP_NORM has its trials
    evaluated without derivatives. ``q`` (n,) holds the start on entry and the solution on exit.
    Returns (converged: max |scale r| <= tol, Newton steps, max |scale r|)."""
    n, nt = q.size, offsets.shape[1]
    ws = rod_workspace(n, h.size + 1, nt)
    out, trial = rod_outputs(n, nt), rod_outputs(n, nt)
    qt, dx = np.empty(n), np.empty(n)
    A, piv = np.empty((n, n)), np.empty(n, dtype=np.int64)

    def evaluate(qe, derivatives, res):  # a free tip: no tip-moment derivatives
        rod_equations_into(
            qe,
            g0,
            h,
            phi1,
            phi2,
            phi,
            phiW,
            K,
            offsets,
            tensions,
            force,
            moment,
            weights,
            distal,
            derivatives,
            False,
            ws,
            res,
        )

    evaluate(q, True, out)
    r, jac, rt, jt = out[0], out[1], trial[0], trial[1]
    norm = max_abs_scaled(r, scale)
    it = 0
    while norm > tol and it < max_iter and np.isfinite(norm):
        merit0 = 0.0
        for a in range(n):
            dx[a] = -scale[a] * r[a]
            merit0 += 0.5 * dx[a] * dx[a]
            for b in range(n):
                A[a, b] = scale[a] * jac[a, b]
        if not lu_factor(A, piv):
            break
        lu_solve(A, piv, dx)
        if not np.all(np.isfinite(dx)):
            break
        final = norm <= FINAL_STEP_NORM
        alpha = 1.0
        accepted = False
        for _ in range(MAX_HALVINGS + 1):
            for a in range(n):
                qt[a] = q[a] + alpha * dx[a]
            evaluate(qt, not final, trial)
            merit = 0.0
            for a in range(n):
                merit += 0.5 * (scale[a] * rt[a]) ** 2
            if np.isfinite(merit) and (
                merit <= (1.0 - 2.0 * ARMIJO * alpha) * merit0 or np.sqrt(2.0 * merit) <= tol
            ):
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        it += 1
        q[:] = qt
        r[:] = rt
        norm = max_abs_scaled(r, scale)
        if final and norm <= tol:
            break
        if final:  # not the last step after all: its derivatives are needed
            evaluate(q, True, trial)
        jac[:, :] = jt
    return norm <= tol, it, norm


#: batches at least this large run the rod kernels on all cores
PARALLEL_MIN_RODS = 48


class RodModel:
    """Discretised GVS rod: basis on the quadrature grid, stiffness, tendons, compiled equations."""

    def __init__(
        self,
        length: float,
        material: Material,
        basis: StrainBasis,
        n_gauss: int,
        offsets,
        gravity=(0.0, 0.0, 0.0),
        paths=None,
    ):
        self.length, self.material, self.basis, self.n_gauss = float(length), material, basis, int(n_gauss)
        #: tendon offsets at the base (nt, 3), body frame, m
        self.offsets = np.ascontiguousarray(np.atleast_2d(np.asarray(offsets, dtype=float)))
        self.X, self.W = quadrature(self.n_gauss)
        #: tendon paths [d, d'] at the quadrature points (P, nt, 6): ``paths`` (a function of X (P,)
        #: giving them, see tendon_paths) or straight at ``offsets``
        if paths is None:
            self.paths = np.zeros((self.X.size, self.offsets.shape[0], 6))
            self.paths[:, :, :3] = self.offsets[None]
        else:
            self.paths = np.ascontiguousarray(paths(self.X), dtype=float)
        L = self.length
        self.phi = np.ascontiguousarray(basis.evaluate(self.X))  # (P, 6, n)
        self.h, self.phi1, self.phi2 = _zanna_grid(basis, self.X, L)
        self.phiW = np.ascontiguousarray(L * self.W[:, None, None] * np.swapaxes(self.phi, 1, 2))
        self.set_section_stiffness(material.sigma())
        #: the weight's integration over the part distal to each grid point (distal_integration)
        self.distal = distal_integration(self.X)
        self.set_gravity(gravity)

    def set_section_stiffness(self, sigma) -> None:
        """Section stiffness Sigma (6, 6) (for xi = [kappa; nu]) and the generalised stiffness
        K = L sum_k W_k Phi_k^T Sigma Phi_k it gives (``row_scale`` = 1 / diag(K), the residual's
        scaling in the solves)."""
        self.sigma = np.array(sigma, dtype=float)
        self.K = np.einsum("pna,ab,pbm->nm", self.phiW, self.sigma, self.phi)
        self.row_scale = 1.0 / np.diag(self.K)

    def scale_section(self, bending=1.0, torsion=1.0, shear=1.0, axial=1.0) -> None:
        """Multiply the section stiffnesses (EI, G Ix, G A, E A) by the given factors, e.g.
        ``shear=axial=1e6`` for the inextensible, unshearable (Kirchhoff) limit."""
        f = np.array([bending, bending, torsion, shear, shear, axial], dtype=float)
        self.set_section_stiffness(self.sigma * np.sqrt(np.outer(f, f)))

    def set_gravity(self, gravity) -> None:
        """World gravity (3,) m/s^2 -> ``weights`` (P, 3) N: L times the weight per unit length,
        rho A g, at every grid point (the rod's whole weight at each point; ``distal`` integrates it)."""
        mat = self.material
        w = mat.density * mat.area * self.length * np.asarray(gravity, dtype=float)
        self.weights = np.ascontiguousarray(np.broadcast_to(w, (self.X.size, 3)))

    @property
    def dof(self) -> int:
        return self.basis.dof

    @property
    def n_points(self) -> int:
        return self.X.size

    def equations(self, q, g0, tensions, force, moment=None):
        """Residuals and derivatives of M rods at once (all arrays with leading axis M).

        Returns a dict: r (M, n), dq (M, n, n), dforce (M, n, 3), dtension (M, n, nt),
        tip_position (M, 3), tip_rotation (M, 3, 3), tip_velocity (M, 3, n) (world, d p_tip / dq),
        dmoment (M, n, 3), tip_angular_velocity (M, 3, n) (world, d omega_tip / dq).
        """
        q = np.ascontiguousarray(q, dtype=float)
        M, n = q.shape
        nt = self.paths.shape[1]
        g0 = np.ascontiguousarray(np.broadcast_to(g0, (M, 4, 4)), dtype=float)
        force = np.ascontiguousarray(force, dtype=float)
        moment = np.zeros((M, 3)) if moment is None else np.ascontiguousarray(moment, dtype=float)
        out = dict(
            r=np.empty((M, n)),
            dq=np.empty((M, n, n)),
            dforce=np.empty((M, n, 3)),
            dtension=np.empty((M, n, nt)),
            tip_position=np.empty((M, 3)),
            tip_rotation=np.empty((M, 3, 3)),
            tip_velocity=np.empty((M, 3, n)),
            dmoment=np.empty((M, n, 3)),
            tip_angular_velocity=np.empty((M, 3, n)),
        )
        _rods_serial(
            q,
            g0,
            self.h,
            self.phi1,
            self.phi2,
            self.phi,
            self.phiW,
            self.K,
            self.paths,
            np.ascontiguousarray(tensions, dtype=float),
            force,
            moment,
            self.weights,
            self.distal,
            *out.values(),
        )
        return out

    def kinematics(self, q, g0, jacobian=True):
        """Poses (P, 4, 4) and body Jacobians (P, 6, n) at the quadrature points of one rod."""
        return rod_kinematics(
            np.ascontiguousarray(q, dtype=float),
            np.ascontiguousarray(g0, dtype=float),
            self.h,
            self.phi1,
            self.phi2,
            jacobian,
        )

    def backbone(self, q, g0, n_points: int) -> np.ndarray:
        """Centreline points (n_points, 3) at uniform arc length, base to tip, of one rod."""
        h, phi1, phi2 = _zanna_grid(self.basis, np.linspace(0.0, 1.0, int(n_points)), self.length)
        g, _ = rod_kinematics(
            np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(g0, dtype=float), h, phi1, phi2, False
        )
        return g[:, :3, 3].copy()


def distal_integration(X: np.ndarray) -> np.ndarray:
    """Weights (P, P) of the integrals over the distal part of the rod from the grid's values:
    ``sum_m A[k, m] f(X_m) = integral_{X_k}^1 f(X) dX`` for the polynomial of degree P - 1 through the
    P grid points X (0, the Gauss points, 1), so exact for such polynomials and spectrally accurate
    for smooth f (row 0 is the Gauss rule itself). Built in the Legendre basis (well conditioned)."""
    X = np.asarray(X, dtype=float)
    x = 2.0 * X - 1.0
    P = X.size
    V = legendre.legvander(x, P - 1)  # V[m, j] = P_j(x_m)
    Q = legendre.legint(np.eye(P), axis=0)  # antiderivatives of P_0 .. P_{P-1}
    B = 0.5 * (legendre.legval(1.0, Q)[:, None] - legendre.legval(x, Q)).T  # B[k, j] = int_{X_k}^1 P_j
    A = np.linalg.solve(V.T, B.T).T
    A[-1] = 0.0
    return np.ascontiguousarray(A)


def _zanna_grid(basis: StrainBasis, X: np.ndarray, length: float):
    """Interval lengths (m) and the basis at the two Zanna collocation points of each interval."""
    Xa, Xb = X[:-1], X[1:]
    return (
        (Xb - Xa) * length,
        np.ascontiguousarray(basis.evaluate(Xa + _C1 * (Xb - Xa))),
        np.ascontiguousarray(basis.evaluate(Xa + _C2 * (Xb - Xa))),
    )


# ---------------------------------------------------------------------- public single-rod API
@dataclass
class RodSolution:
    """Equilibrium of a clamped rod (base at the origin, tangent +z, world = base frame)."""

    tip_position: np.ndarray  # (3,) m
    tip_rotation: np.ndarray  # (3, 3)
    q: np.ndarray  # (dof,) strain coordinates
    converged: bool
    iterations: int
    residual_norm: float

    @property
    def tip_pose(self) -> np.ndarray:
        g = np.eye(4)
        g[:3, :3], g[:3, 3] = self.tip_rotation, self.tip_position
        return g


_EYE4 = np.eye(4)

DEFAULT_ROD_ORDERS = {"bend_x": 4, "bend_y": 4, "torsion": 2, "shear_x": 2, "shear_y": 2, "elongation": 2}


class Rod:
    """A clamped tendon-driven Cosserat rod (the leg of the robot on its own).

    The rod is clamped at the origin with its tangent along +z and body x along world x. Three
    straight tendons (by default) at ``tendon_offset`` and angles ``tendon_angles_deg`` from body x,
    or ``tendons``: mappings with ``angle_deg``, ``offset``, ``tip_offset``, ``helix_turns`` (routed,
    see :func:`tendon_paths`). Tip loads
    are world-frame dead loads; ``gravity`` (m/s^2, world) adds the rod's own weight.
    """

    def __init__(
        self,
        length=0.3,
        radius=0.03,
        youngs_modulus=1e6,
        poisson_ratio=0.5,
        density=1000.0,
        tendon_offset=0.02,
        tendon_angles_deg=(0.0, 120.0, 240.0),
        orders=None,
        n_gauss=None,
        gravity=(0.0, 0.0, 0.0),
        tendons=None,
    ):
        basis = StrainBasis.from_mapping(orders or DEFAULT_ROD_ORDERS)
        if n_gauss is None:
            n_gauss = max(basis.max_order + 3, 5)
        for name, value in (("length", length), ("radius", radius), ("youngs_modulus", youngs_modulus)):
            if not np.isfinite(value) or value <= 0:
                raise PCRInputError(f"{name} must be a positive finite number, got {value}")
        paths = None
        if tendons is not None:  # routed: angle_deg, offset, tip_offset, helix_turns per tendon
            ts = [dict(t) for t in tendons]
            tendon_offset = [t.get("offset", tendon_offset) for t in ts]
            tendon_angles_deg = [t.get("angle_deg", 0.0) for t in ts]
            tips = [t.get("tip_offset", t.get("offset", 0.0)) for t in ts]
            turns = [t.get("helix_turns", 0.0) for t in ts]

            def paths(X):
                return tendon_paths(X, length, tendon_angles_deg, tendon_offset, tips, turns)

        offsets = np.asarray(tendon_offset, float)[..., None] * np.stack(
            [
                np.cos(np.deg2rad(tendon_angles_deg)),
                np.sin(np.deg2rad(tendon_angles_deg)),
                np.zeros(len(tendon_angles_deg)),
            ],
            axis=-1,
        )
        #: the robot file of :meth:`from_config` (None otherwise), default tip loads (world frame, N
        #: and N m) and the tension model (applied tension = gain * command + bias)
        self.config = None
        self.tip_force, self.tip_moment = np.zeros(3), np.zeros(3)
        self.tension_gain, self.tension_bias = None, None
        self.model = RodModel(
            float(length),
            Material(radius, youngs_modulus, poisson_ratio, density),
            basis,
            int(n_gauss),
            offsets if tendons is not None else tendon_offsets(tendon_offset, tendon_angles_deg),
            gravity,
            paths=paths,
        )

    @classmethod
    def from_config(cls, config) -> "Rod":
        """The single robot of a robot file (``platform: false``, one leg; a RobotConfig): its leg's
        rod, tendons, the file's orders and n_gauss, gravity, and as default tip loads the
        ``platform_mass`` weight plus ``external_force`` / ``external_moment`` (at the free tip).
        Frames: the leg's base frame (body x radially outward at ``base_angle_deg``); for a rod at
        ``base_radius: 0``, ``base_angle_deg: 0`` (e.g. config/robots/till_helical.yaml) that is the
        robot's base frame. Tensions are the robot's commands (``tension_gain`` / ``tension_bias``
        applied)."""
        if config.platform:
            raise PCRInputError(
                f"robot {config.name!r} has a platform: Rod.from_config takes a single robot "
                "(platform: false); solve parallel robots with ParallelRobot"
            )
        (leg,) = config.leg_specs()
        c, s = np.cos(np.deg2rad(leg.base_angle_deg)), np.sin(np.deg2rad(leg.base_angle_deg))
        Rb = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # leg frame in the base frame
        gravity = Rb.T @ np.asarray(config.gravity, dtype=float)
        rod = cls(
            length=leg.length,
            radius=leg.rod_radius,
            youngs_modulus=leg.youngs_modulus,
            poisson_ratio=leg.poisson_ratio,
            density=leg.density,
            orders=dict(config.orders),
            n_gauss=int(config.n_gauss),
            gravity=tuple(gravity),
            tendons=[
                {
                    "angle_deg": t.angle_deg,
                    "offset": t.offset,
                    "tip_offset": t.tip_offset,
                    "helix_turns": t.helix_turns,
                }
                for t in leg.tendons
            ],
        )
        rod.config = config
        rod.tip_force = Rb.T @ (
            np.asarray(config.external_force, dtype=float) + config.platform_mass * np.asarray(config.gravity)
        )
        rod.tip_moment = Rb.T @ np.asarray(config.external_moment, dtype=float)
        rod.tension_gain = np.array([t.tension_gain for t in leg.tendons])
        rod.tension_bias = np.array([t.tension_bias for t in leg.tendons])
        return rod

    @property
    def n_tendons(self) -> int:
        return self.model.offsets.shape[0]

    def _vector(self, value, size, name):
        v = np.zeros(size) if value is None else np.asarray(value, dtype=float).reshape(-1)
        if v.shape != (size,) or not np.all(np.isfinite(v)):
            raise PCRInputError(f"{name} must be {size} finite numbers, got {value!r}")
        return v

    def residual(self, q, tensions, tip_force, tip_moment):
        """Equilibrium residual r (dof,) and Jacobian dr/dq (dof, dof) of the clamped rod."""
        out = self.model.equations(
            np.atleast_2d(q),
            np.eye(4),
            np.atleast_2d(tensions),
            np.atleast_2d(tip_force),
            np.atleast_2d(tip_moment),
        )
        return out["r"][0], out["dq"][0]

    def solve(
        self,
        tensions=None,
        tip_force=None,
        tip_moment=None,
        guess=None,
        tol=1e-11,
        max_iter=60,
        raise_on_failure=False,
    ) -> RodSolution:
        """Static equilibrium under tendon tensions (N, >= 0) and a world-frame dead tip wrench.

        Starts from the straight rest state, or from ``guess`` (a RodSolution or q).
        """
        T = self._vector(tensions, self.n_tendons, "tensions")
        if np.any(T < 0):
            raise PCRInputError(f"tendon tensions must be >= 0 (tendons only pull), got {T}")
        if self.tension_gain is not None:
            T = self.tension_gain * T + self.tension_bias
        f = self.tip_force if tip_force is None else self._vector(tip_force, 3, "tip_force")
        mo = self.tip_moment if tip_moment is None else self._vector(tip_moment, 3, "tip_moment")
        m = self.model
        if isinstance(guess, RodSolution):
            guess = guess.q
        q = np.zeros(m.dof) if guess is None else np.array(guess, dtype=float).reshape(-1)
        if q.shape != (m.dof,) or not np.all(np.isfinite(q)):
            raise PCRInputError(f"guess must be {m.dof} finite strain coordinates")
        converged, iterations, norm = rod_newton(
            q,
            _EYE4,
            m.h,
            m.phi1,
            m.phi2,
            m.phi,
            m.phiW,
            m.K,
            m.paths,
            np.ascontiguousarray(T, dtype=float),
            np.ascontiguousarray(f, dtype=float),
            np.ascontiguousarray(mo, dtype=float),
            m.weights,
            m.distal,
            m.row_scale,
            float(tol),
            int(max_iter),
        )
        g, _ = m.kinematics(q, _EYE4, jacobian=False)
        sol = RodSolution(
            g[-1, :3, 3].copy(), g[-1, :3, :3].copy(), q, bool(converged), int(iterations), float(norm)
        )
        if raise_on_failure and not sol.converged:
            raise ConvergenceError(
                f"rod equilibrium did not converge (residual {sol.residual_norm:.3g})", sol
            )
        return sol

    def backbone(self, solution: RodSolution, n_points: int = 20) -> np.ndarray:
        """Centreline points (n_points, 3), m, base to tip."""
        return self.model.backbone(solution.q, np.eye(4), n_points)
