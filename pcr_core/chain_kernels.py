"""Compiled kernels of the closed-chain statics (numba; see :mod:`pcr_core.closed_chain` for the
equations and the state layout).

``model`` is the robot's ``ParallelRobot.kernel_model``, a :class:`ChainModel` (a named tuple of
arrays, sized from the robot file: N legs of n strain coordinates and P quadrature points each, at
most nt tendons per leg, M tensions in all). The entry points called from Python (``solve_one``,
``_solve_serial`` / ``_solve_parallel``, ``_chain_serial`` / ``_chain_parallel``, and those of
:mod:`pcr_core.closed_chain` and :mod:`pcr_core.inverse_tracking`) take it packed, ``arrays``
(:func:`model_arrays`, the robot's ``kernel_arrays``): every float field in one float64 array and
the sizes with ``tension_start`` in one int64 array, a plain pair that numba's dispatcher types and
unboxes in two steps on every call (a named tuple it types in Python, and a tuple of the seventeen
fields costs an unboxing each). :func:`chain_model` rebuilds the named tuple in compiled code as
views of the pair; the robot's ``kernel_model`` holds the same views on the Python side.
Workspaces are allocated once per solve (:func:`chain_workspace`, :func:`newton_workspace`); an
evaluation allocates nothing.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, prange

from pcr_core.block_solve import block_factor, block_solve, block_workspace
from pcr_core.lie import so3_exp_into, so3_log_into
from pcr_core.newton import ARMIJO, FINAL_STEP_NORM, MAX_HALVINGS, max_abs_scaled
from pcr_core.rod import rod_equations_into, rod_outputs, rod_workspace
from pcr_core.scratch import block4, cube, matrix, vector

#: the compiled kernels' robot (every array float64 and C-contiguous unless said otherwise):
#:
#: - base_frames (N, 4, 4): each leg's clamped base pose (base frame); attachments (N, 3): the joint
#:   points a_i in the platform frame, m; f_ext (3,) N, m_ext (3,) N m: the platform's dead wrench
#:   (base frame, about the platform centre)
#: - per leg: h (N, P - 1) interval lengths, m; phiW (N, P, n, 6) = L W_k Phi_k^T; K (N, n, n) the
#:   generalised stiffness; offsets (N, P, nt, 6) the tendon paths [d, d'] at the quadrature points
#:   (body frame, m and m/m; tendons past a leg's count unused); weights (N, P, 3) lumped weight, N
#: - shared by the legs (one basis and quadrature): phi1, phi2 (P - 1, 6, n) the basis at the two
#:   Zanna collocation points of each interval, phi (P, 6, n) at the quadrature points, distal (P, P)
#:   the weight's distal-section map
#: - tensions: tension_start (N + 1,) int64, leg i's tendons are tensions tension_start[i] ..
#:   tension_start[i + 1] - 1; tension_gain, tension_bias (M,): applied tension (N) =
#:   gain x command + bias (dr/dT is taken in the command)
#: - the joints: joint_rotations (N, 3, 3) for fixed joints, R0_i: tip frame i = R_platform R0_i
#:   (the leg's rest orientation in the platform frame); (0, 3, 3) for spherical joints. Its shape
#:   gives the joint size (:func:`joint_size`): 3 unknowns per joint (the tip force) or 6 (force and
#:   moment), so one compiled kernel serves both
#: - strain_rows (n,) int64: the strain row of each basis column (pcr_core.rod.basis_rows; the
#:   evaluations' strain sums take one product per column)
ChainModel = namedtuple(
    "ChainModel",
    (
        "base_frames",
        "attachments",
        "f_ext",
        "m_ext",
        "h",
        "phi1",
        "phi2",
        "phi",
        "phiW",
        "K",
        "offsets",
        "weights",
        "distal",
        "tension_start",
        "tension_gain",
        "tension_bias",
        "joint_rotations",
        "strain_rows",
    ),
)


#: the model's integer fields, packed after the sizes in ``dims`` (:func:`model_arrays`)
INT_FIELDS = ("tension_start", "strain_rows")
#: the packed model's float fields, in the order of :func:`chain_model`
PACKED_FIELDS = tuple(f for f in ChainModel._fields if f not in INT_FIELDS)
#: the packed model's sizes: dims[:6] = (N, n, P, nt, M, fixed-joint rotations), then tension_start
#: (N + 1) and strain_rows (n)
N_DIMS = 6


def model_arrays(model: ChainModel) -> tuple:
    """Pack a :class:`ChainModel` for the compiled entry points: ``(values, dims)``, every float
    field of ``model`` flattened into ``values`` (float64, in :data:`PACKED_FIELDS` order) and
    ``dims`` (int64) = (N, n, P, nt, M, joint_rotations.shape[0]) followed by ``tension_start``
    (N + 1) and ``strain_rows`` (n). Returns ``(view, arrays)``: the ChainModel of views of
    ``values`` and ``dims`` (the same numbers) and the pair that :func:`chain_model` unpacks."""
    n_legs, P, nt = model.offsets.shape[:3]
    n = model.K.shape[1]
    dims = np.concatenate(
        [
            [n_legs, n, P, nt, model.tension_gain.size, model.joint_rotations.shape[0]],
            model.tension_start,
            model.strain_rows,
        ]
    ).astype(np.int64)
    values = np.concatenate([np.asarray(getattr(model, f), dtype=float).ravel() for f in PACKED_FIELDS])
    t0 = N_DIMS + n_legs + 1
    view, o = {"tension_start": dims[N_DIMS:t0], "strain_rows": dims[t0:]}, 0
    for f in PACKED_FIELDS:
        shape = np.shape(getattr(model, f))
        size = int(np.prod(shape))
        view[f] = values[o : o + size].reshape(shape)
        o += size
    return ChainModel(**view), (values, dims)


def packed_arrays(model) -> tuple:
    """The packed pair (:func:`model_arrays`) of a robot's ``kernel_model`` (the arrays its fields
    view), of any other :class:`ChainModel` (packed now), or ``model`` itself if it is a pair."""
    if not isinstance(model, ChainModel):
        return model
    values, dims = model.f_ext.base, model.tension_start.base
    if (
        isinstance(values, np.ndarray)
        and isinstance(dims, np.ndarray)
        and all(np.shares_memory(getattr(model, f), values) for f in ("base_frames", "distal", "K"))
    ):
        return values, dims
    return model_arrays(model)[1]


@njit(cache=True)
def chain_model(arrays):
    """The :class:`ChainModel` of a packed model (:func:`model_arrays`), views of its arrays, in
    compiled code."""
    values, dims = arrays
    n_legs, n, P, nt, m, nr = dims[0], dims[1], dims[2], dims[3], dims[4], dims[5]
    base_frames, o = cube(values, 0, n_legs, 4, 4)
    attachments, o = matrix(values, o, n_legs, 3)
    f_ext, o = vector(values, o, 3)
    m_ext, o = vector(values, o, 3)
    h, o = matrix(values, o, n_legs, P - 1)
    phi1, o = cube(values, o, P - 1, 6, n)
    phi2, o = cube(values, o, P - 1, 6, n)
    phi, o = cube(values, o, P, 6, n)
    phiW, o = block4(values, o, n_legs, P, n, 6)
    K, o = cube(values, o, n_legs, n, n)
    offsets, o = block4(values, o, n_legs, P, nt, 6)
    weights, o = cube(values, o, n_legs, P, 3)
    distal, o = matrix(values, o, P, P)
    gain, o = vector(values, o, m)
    bias, o = vector(values, o, m)
    joint_rotations, o = cube(values, o, nr, 3, 3)
    return ChainModel(
        base_frames,
        attachments,
        f_ext,
        m_ext,
        h,
        phi1,
        phi2,
        phi,
        phiW,
        K,
        offsets,
        weights,
        distal,
        dims[N_DIMS : N_DIMS + n_legs + 1],
        gain,
        bias,
        joint_rotations,
        dims[N_DIMS + n_legs + 1 : N_DIMS + n_legs + 1 + n],
    )


@njit(cache=True)
def model_sizes(model):
    """(legs N, strain coordinates per leg n, tendon slots per leg nt, quadrature points P, tensions M)."""
    return (
        model.K.shape[0],
        model.K.shape[1],
        model.offsets.shape[2],
        model.phi.shape[0],
        model.tension_gain.size,
    )


@njit(cache=True)
def joint_size(model):
    """Unknowns (and rows) per platform joint: 3 for spherical joints (the tip force), 6 for fixed
    ones (tip force, then tip moment)."""
    return 6 if model.joint_rotations.shape[0] > 0 else 3


@njit(cache=True)
def retract_one(x, dx, alpha, r0, out, ws):
    """out = x + alpha dx, except the rotation vector: R <- exp(skew(alpha dtheta)) R.
    ``ws``: the chain workspace (its 3x3 / 3-vector scratch is used)."""
    R, Rd, Rn, v = ws[2], ws[8], ws[9], ws[3]
    for j in range(x.size):
        out[j] = x[j] + alpha * dx[j]
    so3_exp_into(x[r0 : r0 + 3], R)
    for a in range(3):
        v[a] = alpha * dx[r0 + a]
    so3_exp_into(v, Rd)
    for i in range(3):
        for j in range(3):
            Rn[i, j] = Rd[i, 0] * R[0, j] + Rd[i, 1] * R[1, j] + Rd[i, 2] * R[2, j]
    so3_log_into(Rn, out[r0 : r0 + 3])


@njit(cache=True)
def _retract_kernel(x, dx, alpha, r0, n, nt, P, out):
    ws = chain_workspace(n, nt, P)
    for i in range(x.shape[0]):
        retract_one(x[i], dx[i], alpha[i], r0, out[i], ws)


@njit(cache=True)
def chain_workspace(n, nt, P):
    """Scratch of one configuration's evaluations (allocated once per solve): the rod workspace and
    outputs, the platform rotation, 3-vectors, the leg's strains and tensions, 3x3 scratch, the tip
    moment (zero unless the joints are fixed) and the fixed joint's 3x3 scratch (views of one buffer,
    :mod:`pcr_core.scratch`)."""
    buf = np.empty(66 + n + nt)
    R, o = matrix(buf, 0, 3, 3)
    aw, o = vector(buf, o, 3)
    lam, o = vector(buf, o, 3)
    qv, o = vector(buf, o, n)
    Tl, o = vector(buf, o, nt)
    zero3, o = vector(buf, o, 3)
    Rd, o = matrix(buf, o, 3, 3)
    Rn, o = matrix(buf, o, 3, 3)
    mt, o = vector(buf, o, 3)
    D, o = matrix(buf, o, 3, 3)
    E, o = matrix(buf, o, 3, 3)
    Q, o = matrix(buf, o, 3, 3)
    assert o == buf.size
    zero3[:] = 0.0
    mt[:] = 0.0
    return (rod_workspace(n, P, nt), rod_outputs(n, nt), R, aw, lam, qv, Tl, zero3, Rd, Rn, mt, D, E, Q)


@njit(cache=True, inline="always")
def model_workspace(model):
    """:func:`chain_workspace` for ``model``, its basis' strain rows written in (the evaluations'
    strain sums one product per column). Inlined into its callers (numba IR): a call would pass the
    model's eighteen arrays by value."""
    _, n, nt, P, _ = model_sizes(model)
    ws = chain_workspace(n, nt, P)
    ws[0][24][:] = model.strain_rows
    return ws


@njit(cache=True)
def chain_eval(xs, Ti, model, ri, ji, di, derivatives, ws):
    """Residual rows ri (nx,), Jacobian ji (nx, nx) and tension derivative di (nx, M) of one
    configuration (see :mod:`pcr_core.closed_chain`), with the scratch ``ws`` (:func:`chain_workspace`);
    no allocation, no BLAS. Without ``derivatives`` ji and di are not written (scratch).

    Joint i's rows (at l0 + nj i, nj = :func:`joint_size`): p_tip - (p + R a) (3), and for a fixed
    joint the rotation rows e = vee(E - E^T) / 2 of E = (R R0_i)^T R_tip (3, zero iff the tip frame
    is R R0_i; de = (tr(E) I - E) / 2 (R R0_i)^T (dw_tip - dtheta) for world increments)."""
    rws, rout, R, aw, lam, qv, Tl = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6]
    mt, D, E, Q = ws[10], ws[11], ws[12], ws[13]
    rl, jqq, jqf, jqt, p_tip, R_tip, C_tip, jqm, C_rot = rout
    n_legs, n = model.K.shape[0], model.K.shape[1]
    nt = model.offsets.shape[2]
    nj = joint_size(model)
    fixed = nj == 6
    t_start, gain, bias = model.tension_start, model.tension_gain, model.tension_bias
    f_ext, m_ext = model.f_ext, model.m_ext
    nx = xs.size
    if derivatives:
        for a in range(nx):
            for b in range(nx):
                ji[a, b] = 0.0
            for b in range(di.shape[1]):
                di[a, b] = 0.0
    p0, r0, l0 = n_legs * n, n_legs * n + 3, n_legs * n + 6
    so3_exp_into(xs[r0 : r0 + 3], R)
    for a in range(3):
        ri[p0 + a] = f_ext[a]
        ri[r0 + a] = m_ext[a]
    for leg in range(n_legs):
        q0 = leg * n
        c = l0 + nj * leg
        t0, nl = t_start[leg], t_start[leg + 1] - t_start[leg]
        for a in range(n):
            qv[a] = xs[q0 + a]
        for a in range(3):
            lam[a] = xs[c + a]
        if fixed:  # else mt stays zero: a spherical joint carries no moment
            for a in range(3):
                mt[a] = xs[c + 3 + a]
        for a in range(nt):
            Tl[a] = gain[t0 + a] * Ti[t0 + a] + bias[t0 + a] if a < nl else 0.0
        rod_equations_into(
            qv,
            model.base_frames[leg],
            model.h[leg],
            model.phi1,
            model.phi2,
            model.phi,
            model.phiW[leg],
            model.K[leg],
            model.offsets[leg],
            Tl,
            lam,
            mt,
            model.weights[leg],
            model.distal,
            derivatives,
            fixed,
            rws,
            rout,
        )
        at = model.attachments[leg]
        for a in range(3):
            aw[a] = R[a, 0] * at[0] + R[a, 1] * at[1] + R[a, 2] * at[2]
        for a in range(n):
            ri[q0 + a] = rl[a]
        # platform: -sum lambda + f_ext = 0;  -sum ((R a) x lambda + m) + m_ext = 0
        ri[p0 + 0] -= lam[0]
        ri[p0 + 1] -= lam[1]
        ri[p0 + 2] -= lam[2]
        ri[r0 + 0] -= aw[1] * lam[2] - aw[2] * lam[1]
        ri[r0 + 1] -= aw[2] * lam[0] - aw[0] * lam[2]
        ri[r0 + 2] -= aw[0] * lam[1] - aw[1] * lam[0]
        # joint: p_tip - (p + R a) = 0
        for a in range(3):
            ri[c + a] = p_tip[a] - xs[p0 + a] - aw[a]
        if fixed:
            R0 = model.joint_rotations[leg]
            for a in range(3):
                ri[r0 + a] -= mt[a]
                for b in range(3):
                    D[a, b] = R[a, 0] * R0[0, b] + R[a, 1] * R0[1, b] + R[a, 2] * R0[2, b]
            for a in range(3):
                for b in range(3):
                    E[a, b] = D[0, a] * R_tip[0, b] + D[1, a] * R_tip[1, b] + D[2, a] * R_tip[2, b]
            ri[c + 3] = 0.5 * (E[2, 1] - E[1, 2])
            ri[c + 4] = 0.5 * (E[0, 2] - E[2, 0])
            ri[c + 5] = 0.5 * (E[1, 0] - E[0, 1])
        if not derivatives:
            continue
        for a in range(n):
            for b in range(n):
                ji[q0 + a, q0 + b] = jqq[a, b]
            for b in range(3):
                ji[q0 + a, c + b] = jqf[a, b]
            for b in range(nl):
                di[q0 + a, t0 + b] = jqt[a, b] * gain[t0 + b]
        for a in range(3):
            ji[p0 + a, c + a] = -1.0
            ji[c + a, p0 + a] = -1.0
            for b in range(n):
                ji[c + a, q0 + b] = C_tip[a, b]
        # d(moment)/dlambda = -skew(R a), d(joint)/dtheta = skew(R a)
        for i, j, v in (
            (0, 1, -aw[2]),
            (0, 2, aw[1]),
            (1, 0, aw[2]),
            (1, 2, -aw[0]),
            (2, 0, -aw[1]),
            (2, 1, aw[0]),
        ):
            ji[r0 + i, c + j] = -v
            ji[c + i, r0 + j] = v
        # d(moment)/dtheta = -skew(lambda) skew(R a) = -(R a lambda^T - (lambda . R a) I)
        la = lam[0] * aw[0] + lam[1] * aw[1] + lam[2] * aw[2]
        for i in range(3):
            for j in range(3):
                ji[r0 + i, r0 + j] -= aw[i] * lam[j]
            ji[r0 + i, r0 + i] += la
        if fixed:
            for a in range(n):
                for b in range(3):
                    ji[q0 + a, c + 3 + b] = jqm[a, b]
            # Q = (tr(E) I - E) D^T / 2: d(rotation rows) = Q (C_rot dq - dtheta)
            tr = E[0, 0] + E[1, 1] + E[2, 2]
            for i in range(3):
                ji[r0 + i, c + 3 + i] = -1.0
                for j in range(3):
                    acc = tr * D[j, i]
                    for k in range(3):
                        acc -= E[i, k] * D[j, k]
                    Q[i, j] = 0.5 * acc
            for i in range(3):
                for j in range(3):
                    ji[c + 3 + i, r0 + j] = -Q[i, j]
                for b in range(n):
                    ji[c + 3 + i, q0 + b] = (
                        Q[i, 0] * C_rot[0, b] + Q[i, 1] * C_rot[1, b] + Q[i, 2] * C_rot[2, b]
                    )


@njit(cache=True)
def _chain_serial(x, T, arrays, r, jac, dT, derivatives):
    model = chain_model(arrays)
    ws = model_workspace(model)
    for i in range(x.shape[0]):
        chain_eval(x[i], T[i], model, r[i], jac[i], dT[i], derivatives, ws)


@njit(cache=True, parallel=True)
def _chain_parallel(x, T, arrays, r, jac, dT, derivatives):
    for i in prange(x.shape[0]):
        # rebuilt in the loop body: numba's parallel region cannot take a named tuple made outside it
        model = chain_model(arrays)
        ws = model_workspace(model)
        chain_eval(x[i], T[i], model, r[i], jac[i], dT[i], derivatives, ws)


@njit(cache=True)
def newton_workspace(nx, model):
    """Scratch of one Newton run: trial state/residual/derivatives, right-hand side, step (views of
    one buffer), the chain workspace, the block factorisation."""
    n_legs, n, nt, P, m = model_sizes(model)
    buf = np.empty(nx * (nx + m + 4))
    xt, o = vector(buf, 0, nx)
    rt, o = vector(buf, o, nx)
    jt, o = matrix(buf, o, nx, nx)
    dTt, o = matrix(buf, o, nx, m)
    b, o = vector(buf, o, nx)
    dx, o = vector(buf, o, nx)
    assert o == buf.size
    return xt, rt, jt, dTt, b, dx, model_workspace(model), block_workspace(n, n_legs, joint_size(model))


@njit(cache=True)
def linear_step(jac, b, scale, dx, bws, n, n_legs):
    """dx = jac^-1 b: the block-condensed solve (pcr_core.block_solve); on a singular block, the
    dense LU of the row-scaled system. Returns False if no finite step was found."""
    if block_factor(jac, n, n_legs, bws):
        block_solve(jac, n, n_legs, bws, b, dx)
    else:
        nx = b.size
        js, rs = np.empty((nx, nx)), np.empty(nx)
        for a in range(nx):
            rs[a] = b[a] * scale[a]
            for c in range(nx):
                js[a, c] = jac[a, c] * scale[a]
        try:
            dx[:] = np.linalg.solve(js, rs)
        except Exception:
            return False
    for a in range(dx.size):
        if not np.isfinite(dx[a]):
            return False
    return True


@njit(cache=True)
def _newton_one(Ti, model, scale, r0, tol, max_iter, x, r, jac, dT, predict, Tp, Jp, Dp, ws, exact):
    """Damped Newton (Armijo backtracking on 0.5 |scaled r|^2, the constants of
    :mod:`pcr_core.newton`) for one configuration, in place.

    x holds the start state on entry and the solution on exit; r the residual there, jac and dT its
    derivatives at the solution, or, without ``exact``, at the last linearisation: the start of the
    final step (taken from max |scaled r| <= FINAL_STEP_NORM, within that converged step of the
    solution; what the next warm start's predictor needs, one evaluation's derivatives cheaper). With
    ``predict``, x is the equilibrium at tensions Tp with Jacobians Jp, Dp
    and the start is the first-order predictor x + dx/dT (Ti - Tp), dx/dT = -Jp^-1 Dp. The linear
    steps are block-condensed (pcr_core.block_solve). Returns (converged, iterations, max |scaled r|).
    """
    n_legs, n = model.K.shape[0], model.K.shape[1]
    xt, rt, jt, dTt, b, dx, cws, bws = ws
    if predict:
        for a in range(x.size):
            acc = 0.0
            for j in range(Ti.size):
                acc -= Dp[a, j] * (Ti[j] - Tp[j])
            b[a] = acc
        if linear_step(Jp, b, scale, dx, bws, n, n_legs):
            retract_one(x, dx, 1.0, r0, xt, cws)
            x[:] = xt
    chain_eval(x, Ti, model, r, jac, dT, True, cws)
    norm = max_abs_scaled(r, scale)
    it = 0
    while norm > tol and it < max_iter and np.isfinite(norm):
        for a in range(x.size):
            b[a] = -r[a]
        if not linear_step(jac, b, scale, dx, bws, n, n_legs):
            break
        merit0 = 0.0
        for a in range(x.size):
            merit0 += 0.5 * (r[a] * scale[a]) ** 2
        final = not exact and norm <= FINAL_STEP_NORM  # the last step: trials without derivatives
        alpha = 1.0
        accepted = False
        for _ in range(MAX_HALVINGS + 1):
            retract_one(x, dx, alpha, r0, xt, cws)
            chain_eval(xt, Ti, model, rt, jt, dTt, not final, cws)
            merit = 0.0
            for a in range(x.size):
                merit += 0.5 * (rt[a] * scale[a]) ** 2
            if np.isfinite(merit) and (
                merit <= (1.0 - 2.0 * ARMIJO * alpha) * merit0 or np.sqrt(2.0 * merit) <= tol
            ):
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        it += 1
        if final and max_abs_scaled(rt, scale) <= tol:
            x[:], r[:] = xt, rt  # converged; jac, dT stay those of the step's start
            return True, it, max_abs_scaled(r, scale)
        if final:  # not the last step after all: derivatives needed
            chain_eval(xt, Ti, model, rt, jt, dTt, True, cws)
        x[:], r[:], jac[:, :], dT[:, :] = xt, rt, jt, dTt
        norm = max_abs_scaled(r, scale)
    return norm <= tol, it, norm


@njit(cache=True)
def _solve_serial(
    X, T, arrays, scale, r0, tol, max_iter, R, JAC, DT, conv, iters, norms, predict, Tp, Jp, Dp, exact
):
    model = chain_model(arrays)
    ws = newton_workspace(X.shape[1], model)
    _solve_range(
        0,
        X.shape[0],
        X,
        T,
        model,
        scale,
        r0,
        tol,
        max_iter,
        R,
        JAC,
        DT,
        conv,
        iters,
        norms,
        predict,
        Tp,
        Jp,
        Dp,
        ws,
        exact,
    )


@njit(cache=True)
def _solve_range(
    i0,
    i1,
    X,
    T,
    model,
    scale,
    r0,
    tol,
    max_iter,
    R,
    JAC,
    DT,
    conv,
    iters,
    norms,
    predict,
    Tp,
    Jp,
    Dp,
    ws,
    exact,
):
    """Newton on configurations i0 .. i1 - 1. If JAC / DT hold fewer rows than X (one), the
    Jacobians at the solutions are not kept: that row is the scratch of every configuration (a
    batch that only wants the equilibria writes no N x nx x nx array)."""
    keep = JAC.shape[0] == X.shape[0]
    last = Jp.shape[0] - 1
    jac_s, dT_s = np.empty(JAC.shape[1:]), np.empty(DT.shape[1:])
    for i in range(i0, i1):
        jac, dT = (JAC[i], DT[i]) if keep else (jac_s, dT_s)
        k = min(i, last)
        conv[i], iters[i], norms[i] = _newton_one(
            T[i],
            model,
            scale,
            r0,
            tol,
            max_iter,
            X[i],
            R[i],
            jac,
            dT,
            predict,
            Tp[k],
            Jp[k],
            Dp[k],
            ws,
            exact,
        )


@njit(cache=True)
def solve_one(x0, T, arrays, scale, r0, tol, max_iter, predict, Tp, Jp, Dp, exact):
    """The single-configuration solve of the warm path, everything allocated here: Newton from x0
    (nx,) at tensions T (M,) for the robot ``arrays`` (:func:`model_arrays`), with the first-order
    predictor from (Tp, Jp, Dp) if ``predict`` (see :func:`_newton_one`, also for ``exact``). Returns
    (out, converged, iterations, max |scaled r|): ``out`` holds, one after the other, x (nx,), r (nx,),
    dr/dx (nx, nx), dr/dT (nx, M) and the platform rotation (3, 3) (:func:`solve_one_parts`; one array
    to box instead of five)."""
    model = chain_model(arrays)
    nx = x0.size
    out = np.empty(nx * (2 + nx + T.size) + 9)
    x, o = vector(out, 0, nx)
    r, o = vector(out, o, nx)
    jac, o = matrix(out, o, nx, nx)
    dT, o = matrix(out, o, nx, T.size)
    R, o = matrix(out, o, 3, 3)
    x[:] = x0
    conv, it, norm = _newton_one(
        T,
        model,
        scale,
        r0,
        tol,
        max_iter,
        x,
        r,
        jac,
        dT,
        predict,
        Tp,
        Jp,
        Dp,
        newton_workspace(nx, model),
        exact,
    )
    so3_exp_into(x[r0 : r0 + 3], R)
    return out, conv, it, norm


def solve_one_parts(nx: int, m: int) -> tuple:
    """Where :func:`solve_one`'s ``out`` holds its parts, for nx unknowns and M tensions: ((slice,
    shape) of x, r, dr/dx, dr/dT and the rotation)."""
    sizes = ((nx,), (nx,), (nx, nx), (nx, m), (3, 3))
    parts, o = [], 0
    for shape in sizes:
        size = int(np.prod(shape))
        parts.append((slice(o, o + size), shape))
        o += size
    return tuple(parts)


#: configurations per work item of the parallel solve (one workspace each)
PARALLEL_CHUNK = 16


@njit(cache=True, parallel=True)
def _solve_parallel(
    X, T, arrays, scale, r0, tol, max_iter, R, JAC, DT, conv, iters, norms, predict, Tp, Jp, Dp, exact
):
    N = X.shape[0]
    n_chunks = (N + PARALLEL_CHUNK - 1) // PARALLEL_CHUNK
    for c in prange(n_chunks):
        model = chain_model(arrays)  # in the loop body (see _chain_parallel)
        ws = newton_workspace(X.shape[1], model)
        _solve_range(
            c * PARALLEL_CHUNK,
            min(N, (c + 1) * PARALLEL_CHUNK),
            X,
            T,
            model,
            scale,
            r0,
            tol,
            max_iter,
            R,
            JAC,
            DT,
            conv,
            iters,
            norms,
            predict,
            Tp,
            Jp,
            Dp,
            ws,
            exact,
        )
