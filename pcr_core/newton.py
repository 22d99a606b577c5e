"""Batched Newton's method with an Armijo backtracking line search.

Solves N independent square systems r(x) = 0 at once. ``fun(x, rows)`` maps the states x (len(rows), nx)
of batch rows ``rows`` to the (scaled) residuals and their Jacobians (len(rows), nx, nx) with
respect to the step coordinates;
``retract(x, dx, alpha)`` applies the step (a plain ``x + alpha dx`` on vector spaces, a group
update for rotations). A sample has converged when ``max |r| <= tol``. The line-search constants and
the scaled residual norm (:func:`max_abs_scaled`) are shared with the compiled solvers (the closed
chain's and the single rod's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

#: Newton's line-search constants, used by this module and the compiled solvers (closed_chain)
#: step halvings tried before a step is rejected (so 1 + MAX_HALVINGS trial steps)
MAX_HALVINGS = 12
#: Armijo sufficient-decrease constant c on the merit 1/2 |r|^2: accept when
#: merit(alpha) <= (1 - 2 c alpha) merit(0)
ARMIJO = 1e-4
#: compiled solvers: a Newton step taken from a state whose max |scaled residual| is at most this is
#: expected to be the last one (quadratic convergence; measured: from 2e-3 one step reaches < 1e-12),
#: so its trial states are evaluated without derivatives and the returned Jacobians are those of the
#: step's start; if that trial does not converge after all, it is re-evaluated with derivatives
FINAL_STEP_NORM = 1e-3


@njit(cache=True)
def max_abs_scaled(r, scale):
    """max_j |r_j scale_j| of the residual r (nx,) with the row scales ``scale`` (nx,); inf if any
    scaled entry is not finite (the compiled solvers' convergence measure)."""
    m = 0.0
    for j in range(r.size):
        v = abs(r[j] * scale[j])
        if not np.isfinite(v):
            return np.inf
        m = max(m, v)
    return m


@dataclass
class NewtonResult:
    x: np.ndarray  # (N, nx) final states
    converged: np.ndarray  # (N,) bool
    iterations: np.ndarray  # (N,) int, Newton steps taken
    residual_norm: np.ndarray  # (N,) max |r| at the final state
    jacobian: np.ndarray  # (N, nx, nx) Jacobian at the final state


def newton_solve(fun, retract, x0, tol=1e-10, max_iter=50, max_halvings=MAX_HALVINGS, armijo=ARMIJO):
    """Damped Newton on a batch; never raises on non-convergence (flags it instead)."""
    x = np.array(x0, dtype=float, copy=True)
    N = x.shape[0]
    r, jac = fun(x, np.arange(N))
    norm = _max_abs(r)
    iterations = np.zeros(N, dtype=int)
    failed = ~np.isfinite(norm)
    for _ in range(max_iter):
        active = (norm > tol) & ~failed
        if not active.any():
            break
        idx = np.flatnonzero(active)
        try:
            dx = -np.linalg.solve(jac[idx], r[idx][..., None])[..., 0]
        except np.linalg.LinAlgError:
            dx = np.stack([_safe_step(jac[i], r[i]) for i in idx])
        bad = ~np.all(np.isfinite(dx), axis=1)
        if bad.any():
            failed[idx[bad]] = True
            keep = ~bad
            idx, dx = idx[keep], dx[keep]
            if idx.size == 0:
                break
        merit0 = 0.5 * np.einsum("ij,ij->i", r[idx], r[idx])
        alpha = np.ones(idx.size)
        pending = np.arange(idx.size)
        for _ in range(max_halvings + 1):
            sel = idx[pending]
            xt = retract(x[sel], dx[pending], alpha[pending])
            rt, jt = fun(xt, sel)
            merit = 0.5 * np.einsum("ij,ij->i", rt, rt)
            ok = np.isfinite(merit) & (merit <= (1.0 - 2.0 * armijo * alpha[pending]) * merit0[pending])
            # tiny residuals: accept full steps limited only by round-off
            ok |= np.isfinite(merit) & (np.sqrt(2.0 * merit) <= tol)
            acc = sel[ok]
            x[acc], r[acc], jac[acc] = xt[ok], rt[ok], jt[ok]
            pending = pending[~ok]
            if pending.size == 0:
                break
            alpha[pending] *= 0.5
        else:
            # no acceptable step: stagnation (converged to round-off or a failure)
            failed[idx[pending]] = True
        iterations[idx] += 1
        norm = _max_abs(r)
    converged = (norm <= tol) & np.isfinite(norm)
    return NewtonResult(x, converged, iterations, norm, jac)


def _max_abs(r):
    with np.errstate(invalid="ignore"):
        out = np.max(np.abs(r), axis=1)
    return np.where(np.all(np.isfinite(r), axis=1), out, np.inf)


def _safe_step(jac, r):
    try:
        return -np.linalg.solve(jac, r)
    except np.linalg.LinAlgError:
        return -np.linalg.lstsq(jac, r, rcond=None)[0]
