"""Compiled tracking step of the physics inverse: KKT-Newton with the previous active set.

For a tracking query (the previous query's equilibrium, Hessian model B and active bounds known),
each iteration at (x, T) linearises the statics (residual r, Jacobians J = dr/dx, D = dr/dT; one
block factorisation, X = -J^-1 D (one leg solve per tension column: block_solve_tensions) and
the Newton correction -J^-1 r), forms the linearised target
``S dT = e`` (position rows (p* - p - dp_r) / L, and for pose targets the rotation error rows), and
solves the equality-constrained QP

    min 1/2 d' B d + g' d   s.t.  S d = e,  d_i = bound_i - T_i on the previous active bounds

through its KKT system (dense LU, at most M + 6 unknowns for M
tensions). The answer is accepted only if it keeps the
free tensions inside their bounds and the active bounds' multipliers have the right sign (the
solution of the bounded QP then); otherwise the caller falls back (pcr_core.inverse's quadprog
path). State and tensions then move together and the residual is re-evaluated. The convergence
test is the SQP's (pcr_core.inverse). Everything runs in one compiled call (no Python per
iteration); the time budget is checked inside it, on the monotonic clock (:func:`monotonic_s`), at
the start of each iteration.
"""

from __future__ import annotations

import time

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from pcr_core.block_solve import (
    block_factor,
    block_solve,
    block_solve_tensions,
    block_workspace,
    lu_factor,
    lu_solve,
)
from pcr_core.chain_kernels import (
    chain_eval,
    chain_model,
    joint_size,
    max_abs_scaled,
    model_sizes,
    model_workspace,
    retract_one,
)
from pcr_core.lie import so3_exp_into, so3_log_into
from pcr_core.newton import FINAL_STEP_NORM

#: status codes of :func:`track` (TIMED_OUT: the budget ran out; the start is untouched only at
#: iteration 0, see ``track``)
CONVERGED, FALLBACK, TIMED_OUT = 1, 0, 2
_CLOCK_MONOTONIC = time.CLOCK_MONOTONIC  # the clock of time.monotonic / time.perf_counter (Linux)


@intrinsic
def _clock_monotonic(typingctx):
    """The monotonic clock, s, read in compiled code: a direct call of libc's clock_gettime (a symbol
    resolved by name when the kernel is loaded, so the kernel stays cacheable)."""

    def codegen(context, builder, signature, args):
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        timespec = ir.LiteralStructType([i64, i64])
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i32, [i32, timespec.as_pointer()]), "clock_gettime"
        )
        ts = cgutils.alloca_once(builder, timespec)
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
        sec = builder.sitofp(builder.load(cgutils.gep_inbounds(builder, ts, 0, 0)), f64)
        nsec = builder.sitofp(builder.load(cgutils.gep_inbounds(builder, ts, 0, 1)), f64)
        return builder.fadd(sec, builder.fmul(nsec, ir.Constant(f64, 1e-9)))

    return types.float64(), codegen


@njit(cache=True)
def monotonic_s() -> float:
    """The kernels' clock, s (the same clock as ``time.monotonic``)."""
    return _clock_monotonic()


#: a correction step (the second or a later step of a query: the first moves the tensions to the new
#: target) whose tension change is at most this fraction of the upper bound, taken from an iterate with
#: max |scaled residual| <= FINAL_STEP_NORM, is expected to be the last: its result is evaluated without
#: derivatives, and the answer carries the derivatives and dx/dT of that step's start. Measured on
#: tracking steps of 0.0126-1.6 mm: second steps of 1.1e-6-1.8e-2 N from residuals 1.2e-9-1.9e-5 land
#: at 2e-16-7e-12 (tolerance 1e-10); a prediction that fails costs one evaluation without derivatives
FINAL_TENSION_STEP = 2.5e-3


@njit(cache=True)
def _eq_qp(B, g, S, e, T, lo, hi, act_lo, act_hi, d, nu, K, rhs, piv):
    """The equality QP of the module docstring; d (n,), nu (m,) out. False if its answer is not
    the bounded QP's (a free tension leaves its bounds or an active bound pulls the wrong way)."""
    n, m = T.size, e.size
    free = np.empty(n, np.int64)
    nf = 0
    for i in range(n):
        if act_lo[i]:
            d[i] = lo[i] - T[i]
        elif act_hi[i]:
            d[i] = hi[i] - T[i]
        else:
            free[nf] = i
            nf += 1
    N = nf + m
    for a in range(N):
        for b in range(N):
            K[a, b] = 0.0
    for a in range(nf):
        i = free[a]
        acc = -g[i]
        for j in range(n):
            if act_lo[j] or act_hi[j]:
                acc -= B[i, j] * d[j]
        rhs[a] = acc
        for b in range(nf):
            K[a, b] = B[i, free[b]]
        for c in range(m):
            K[a, nf + c] = -S[c, i]
            K[nf + c, a] = S[c, i]
    for c in range(m):
        acc = e[c]
        for j in range(n):
            if act_lo[j] or act_hi[j]:
                acc -= S[c, j] * d[j]
        rhs[nf + c] = acc
    Kv, rv, pv = K[:N, :N], rhs[:N], piv[:N]
    if not lu_factor(Kv, pv):
        return False
    lu_solve(Kv, pv, rv)
    for a in range(nf):
        d[free[a]] = rv[a]
    for c in range(m):
        nu[c] = rv[nf + c]
    scale = 1e-9 * max(1.0, hi.max())
    for a in range(nf):
        i = free[a]
        if T[i] + d[i] < lo[i] - scale or T[i] + d[i] > hi[i] + scale:
            return False
    for i in range(n):
        if act_lo[i] or act_hi[i]:
            mu = g[i]
            for j in range(n):
                mu += B[i, j] * d[j]
            for c in range(m):
                mu -= S[c, i] * nu[c]
            if act_lo[i] and mu < -1e-9:
                return False
            if act_hi[i] and mu > 1e-9:
                return False
    return True


@njit(cache=True)
def track(
    arrays,
    scale,
    tol,
    x,
    T,
    J,
    D,
    B,
    W,
    Tp,
    kt,
    p_star,
    R_star,
    has_R,
    L,
    lo,
    hi,
    act_lo,
    act_hi,
    p_tol,
    max_iter,
    out,
    res_norm0,
    X0,
    has_X0,
    X,
    Rout,
    budget,
    rest_T,
    has_rest,
):
    """KKT-Newton iterations from the converged equilibrium (x, T) with Jacobians J, D (read only
    without ``X0``) and residual norm ``res_norm0`` (in place: on CONVERGED they hold the answer; the
    residual of the start is taken as zero). T is first clipped to [lo, hi] (the previous answer's
    tensions under this query's bounds). An unchanged target converges at iteration 0 with the start
    returned bit for bit. ``out`` (6,) receives the iterations, the residual norm, the twist psi
    (rad) and, on CONVERGED, the cost (N^2, with the twist term), the position error (m) and the
    rotation error (rad, 0 without ``has_R``); returns CONVERGED or FALLBACK. ``X0`` (with ``has_X0``):
    dx/dT at the start (kept from
    the previous query), which saves the first factorisation; ``X`` (nx, M) receives dx/dT for the
    next query, ``Rout`` (3, 3) the platform rotation at the answer. When the last step was a small
    correction (``FINAL_TENSION_STEP``), J, D and X are those of that step's start, one converged
    Newton correction from the answer (as the forward solver's final step, pcr_core.newton).
    ``budget`` (s, inf = none): the time this call may take; the clock is checked at the start of each
    iteration and TIMED_OUT returned once it is spent (``out[0]``: the iterations done; after
    iteration 0, x and T hold a moved iterate, not an equilibrium). ``arrays``: the robot's
    ``kernel_arrays`` (its ChainModel as a plain tuple, pcr_core.chain_kernels.model_arrays). The twist
    psi (weight ``kt``) is the z component of log(``rest_T`` R) with ``rest_T`` the transposed rest
    orientation (``has_rest``; else psi is the rotation vector's z component, the rest at identity)."""
    deadline = _clock_monotonic() + budget
    model = chain_model(arrays)
    nx = x.size
    n_legs, n, nt, P, M = model_sizes(model)
    t_start = model.tension_start
    p0 = n_legs * n
    r0 = p0 + 3
    hmax = hi.max()
    cws = model_workspace(model)
    bws = block_workspace(n, n_legs, joint_size(model))
    m = 6 if has_R else 3
    dxr, b, xn, dx = np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx)
    S, e, e0 = np.empty((m, M)), np.empty(m), np.empty(m)
    g, d = np.empty(M), np.empty(M)
    K, rhs, piv = np.empty((M + m, M + m)), np.empty(M + m), np.empty(M + m, np.int64)
    Rp, Rr, rot = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    Jt, Dt = np.empty((nx, nx)), np.empty((nx, M))  # scratch of evaluations without derivatives
    r, nu = np.zeros(nx), np.empty(m)  # the residual (the start's taken as zero), the QP's multipliers
    for j in range(M):  # the start within the bounds
        T[j] = min(hi[j], max(lo[j], T[j]))
    res_norm = res_norm0
    it = 0
    stale = False  # J, D, X and the factors are the previous iterate's (last step taken from it)
    out[0] = 0
    while True:
        if _clock_monotonic() > deadline:
            out[0] = it
            return TIMED_OUT
        if it == 0 and has_X0:
            X[:, :] = X0
            dxr[:] = 0.0
        else:
            if not stale:
                if not block_factor(J, n, n_legs, bws):
                    return FALLBACK
                block_solve_tensions(J, n, n_legs, t_start, bws, D, X)
            for a in range(nx):
                b[a] = -r[a]
            block_solve(J, n, n_legs, bws, b, dxr)
        for c in range(3):
            e0[c] = (p_star[c] - x[p0 + c]) / L
            e[c] = e0[c] - dxr[p0 + c] / L
            for j in range(M):
                S[c, j] = X[p0 + c, j] / L
        psi = x[r0 + 2]  # the twist at x: phi_z, or from the rest (Rp, Rr, rot as scratch)
        if has_rest:
            so3_exp_into(x[r0 : r0 + 3], Rp)
            for i in range(3):
                for k in range(3):
                    Rr[i, k] = rest_T[i, 0] * Rp[0, k] + rest_T[i, 1] * Rp[1, k] + rest_T[i, 2] * Rp[2, k]
            so3_log_into(Rr, rot)
            psi = rot[2]
        if has_R:
            so3_exp_into(x[r0 : r0 + 3], Rp)
            for i in range(3):
                for k in range(3):
                    Rr[i, k] = R_star[i, 0] * Rp[k, 0] + R_star[i, 1] * Rp[k, 1] + R_star[i, 2] * Rp[k, 2]
            so3_log_into(Rr, rot)
            for c in range(3):
                e0[3 + c] = rot[c]
                e[3 + c] = rot[c] - dxr[r0 + c]
                for j in range(M):
                    S[3 + c, j] = X[r0 + c, j]
        twist = psi + dxr[r0 + 2]
        cost = 0.5 * kt * twist * twist
        for j in range(M):
            g[j] = W[j] * (T[j] - Tp) + kt * twist * X[r0 + 2, j]
            cost += 0.5 * W[j] * (T[j] - Tp) ** 2
        if not _eq_qp(B, g, S, e, T, lo, hi, act_lo, act_hi, d, nu, K, rhs, piv):
            return FALLBACK
        size, gain, err2 = 0.0, 0.0, 0.0
        for j in range(M):
            size = max(size, abs(d[j]))
            bd = 0.0
            for k in range(M):
                bd += B[j, k] * d[k]
            gain -= g[j] * d[j] + 0.5 * d[j] * bd
        for c in range(m):
            err2 += e0[c] * e0[c]
        err = np.sqrt(err2) * L
        out[0], out[1], out[2] = it, res_norm, twist
        if res_norm <= tol and err <= p_tol and (size <= 1e-7 * hmax or gain <= 1e-10 * max(cost, 1.0)):
            so3_exp_into(x[r0 : r0 + 3], Rout)
            out[3] = cost
            out[4] = np.sqrt(e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]) * L
            out[5] = np.sqrt(rot[0] * rot[0] + rot[1] * rot[1] + rot[2] * rot[2]) if has_R else 0.0
            return CONVERGED
        if stale:  # the derivative-free evaluation did not converge after all: derivatives here
            chain_eval(x, T, model, r, J, D, True, cws)
            stale = False
            continue
        if it == max_iter:
            return FALLBACK
        for a in range(nx):
            acc = dxr[a]
            for j in range(M):
                acc += X[a, j] * d[j]
            dx[a] = acc
        for j in range(M):
            T[j] = min(hi[j], max(lo[j], T[j] + d[j]))
        retract_one(x, dx, 1.0, r0, xn, cws)
        x[:] = xn
        # a small correction from a nearly converged iterate is the last one (FINAL_TENSION_STEP): its
        # result is evaluated without derivatives (the test and the answer keep this iterate's; from
        # iteration 1 on, bws holds the factors of J, which only a derivative evaluation rewrites)
        stale = it > 0 and res_norm <= FINAL_STEP_NORM and size <= FINAL_TENSION_STEP * hmax
        if stale:
            chain_eval(x, T, model, r, Jt, Dt, False, cws)
        else:
            chain_eval(x, T, model, r, J, D, True, cws)
        new = max_abs_scaled(r, scale)
        if not np.isfinite(new) or (it > 0 and new > max(res_norm, tol)):
            return FALLBACK
        res_norm = new
        it += 1
    return FALLBACK
