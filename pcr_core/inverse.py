"""Physics-consistent inverse statics: least-effort tensions that put the platform on a target.

Problem (SI units, base frame)::

    min_T  1/2 sum_j w_j (T_j - T_pre)^2
    s.t.   p(T) = p*                       (platform position at equilibrium)
           [R(T) = R*]                     (optional target orientation)
           max(T_min, T_pre) <= T_j <= T_max

``T_pre`` is a small pretension (default 0.5 N) that keeps every tendon taut; the cost is the
effort above it. Nine tensions and three coordinates leave six degrees of redundancy: the cost
resolves them. The solver is a Gauss-Newton SQP: each iteration solves the forward statics
(warm-started), gets ``dp/dT = -[dr/dx]^-1 dr/dT`` from the same Jacobian the forward solver uses
(implicit function theorem), and solves the bounded, equality-constrained QP of the linearised
problem exactly (quadprog, a dual active-set method). When the linearised target cannot be met
within the bounds the step minimises the remaining position error instead, so an unreachable target
converges to the closest reachable position, flagged ``reachable = False``. Tensions are always
within the bounds; the solver never raises on an unreachable target or a failed iteration.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import quadprog

from pcr_core.errors import PCRInputError
from pcr_core.lie import so3_log


@dataclass
class EffortCost:
    """Effort cost 1/2 sum_j w_j (T_j - pretension)^2 (N^2); tensions are kept >= pretension."""

    pretension: float = 0.5                    # N
    weights: np.ndarray = field(default_factory=lambda: np.ones(9))

    def __post_init__(self):
        self.weights = np.broadcast_to(np.asarray(self.weights, dtype=float), (9,)).copy()
        if not np.isfinite(self.pretension) or self.pretension < 0:
            raise PCRInputError("pretension must be a finite number >= 0 N")
        if not np.all(np.isfinite(self.weights)) or np.any(self.weights <= 0):
            raise PCRInputError("cost weights must be 9 positive finite numbers")

    def __call__(self, T: np.ndarray) -> float:
        d = T - self.pretension
        return 0.5 * float(np.sum(self.weights * d * d))


@dataclass
class InverseResult:
    """Outcome of an inverse query; ``tensions`` are always within the bounds."""

    target: np.ndarray        # (3,) m
    tensions: np.ndarray      # (9,) N
    position: np.ndarray      # (3,) achieved platform position, m
    rotation: np.ndarray      # (3, 3) achieved platform orientation
    error: float              # |position - target|, m
    rotation_error: float     # rad (0 unless a target orientation was given)
    reachable: bool           # the target was met to ``reach_tol``
    converged: bool           # the SQP converged (to the target or to the closest point)
    iterations: int
    cost: float               # effort cost, N^2
    active_lower: np.ndarray  # (9,) bool, tension at its lower bound
    active_upper: np.ndarray  # (9,) bool, tension at its upper bound
    equilibrium: object       # the forward Equilibrium at ``tensions`` (warm start for the next query)
    solve_time_s: float = 0.0

    @property
    def bounds_active(self) -> bool:
        return bool(self.active_lower.any() or self.active_upper.any())

    def to_dict(self) -> dict:
        return {"target": self.target.tolist(), "tensions": self.tensions.tolist(),
                "position": self.position.tolist(), "error_m": self.error,
                "rotation_error_rad": self.rotation_error, "reachable": self.reachable,
                "converged": self.converged, "iterations": self.iterations, "cost": self.cost,
                "active_lower": self.active_lower.tolist(), "active_upper": self.active_upper.tolist(),
                "solve_time_s": self.solve_time_s}


def check_target(target) -> np.ndarray:
    """A target position (3,) in m; NaN/inf or a wrong shape raise PCRInputError."""
    try:
        p = np.array(target, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PCRInputError(f"target must be 3 numbers (x, y, z in m): {exc}") from exc
    if p.shape != (3,):
        raise PCRInputError(f"target must be 3 numbers (x, y, z in m), got {p.size}")
    if not np.all(np.isfinite(p)):
        raise PCRInputError("target contains NaN or inf")
    return p


def solve_inverse(robot, target, guess=None, rotation=None, cost: EffortCost | None = None,
                  tol: float = 1e-9, reach_tol: float = 1e-6, max_iter: int = 40) -> InverseResult:
    """Least-effort tensions placing the platform at ``target`` (3,) m (and at ``rotation`` (3, 3)).

    guess : a previous InverseResult (tracking warm start: its tensions and equilibrium), or
            tensions (9,) N (e.g. from the ANN), or None (cold: all tendons at the pretension).
    tol : position accuracy the SQP converges to (m); reach_tol : a final error above it marks the
          target unreachable (m).
    """
    t0 = time.perf_counter()
    p_star = check_target(target)
    R_star = None
    if rotation is not None:
        R_star = np.array(rotation, dtype=float)
        if R_star.shape != (3, 3) or not np.all(np.isfinite(R_star)):
            raise PCRInputError("rotation must be a finite 3x3 rotation matrix")
        if not np.allclose(R_star @ R_star.T, np.eye(3), atol=1e-6):
            raise PCRInputError("rotation is not orthonormal")
    cost = cost or EffortCost()
    lo_cfg, hi = robot.tension_bounds
    lo = np.maximum(lo_cfg, min(cost.pretension, hi[0]))
    x_state = None
    if isinstance(guess, InverseResult):
        T = guess.tensions.copy()
        x_state = guess.equilibrium.state
    elif guess is not None:
        T = np.array(guess, dtype=float).reshape(-1)
        if T.shape != (9,) or not np.all(np.isfinite(T)):
            raise PCRInputError("guess must be an InverseResult or 9 finite tensions (N)")
    else:
        T = lo.copy()
    T = np.clip(T, lo, hi)
    W = cost.weights
    scale = 1.0 / robot.leg_length                       # constraint rows in units of leg length
    n_rows = 3 if R_star is None else 6

    sol = robot._solve_raw(T, x_state)
    if not sol.converged[0]:                             # bad warm start: fall back to a cold solve
        sol = robot._solve_raw(T, None)
    it, converged, last_err = 0, False, np.inf
    for it in range(1, max_iter + 1):
        x = sol.x[0]
        dx_dT = robot.state_sensitivity(sol.jacobian[0], sol.tension_jacobian[0])
        S = dx_dT[robot._sl_p]
        e = p_star - x[robot._sl_p]
        if R_star is not None:
            Rp = _rotation(x[robot._sl_r])
            S = np.vstack([S, dx_dT[robot._sl_r] * robot.leg_length])
            e = np.concatenate([e, so3_log(R_star @ Rp.T) * robot.leg_length])
        step, feasible = _qp_step(S * scale, e * scale, T, lo, hi, W, cost.pretension)
        err = float(np.linalg.norm(e[:3]))
        if np.max(np.abs(step)) <= 1e-7 * hi[0] and (err <= tol or not feasible
                                                      or err >= last_err * 0.999):
            converged = True
            break
        last_err = min(last_err, err)
        # take the step; halve it while the forward statics fails to converge
        for _ in range(6):
            T_new = np.clip(T + step, lo, hi)
            new = robot._solve_raw(T_new, sol.x[0])
            if new.converged[0]:
                break
            step = 0.5 * step
        else:
            break
        T, sol = T_new, new
    eq = robot._equilibrium(sol, T, 0.0)
    err = float(np.linalg.norm(eq.position - p_star))
    rot_err = 0.0 if R_star is None else float(np.linalg.norm(so3_log(R_star @ eq.rotation.T)))
    reachable = err <= reach_tol and (R_star is None or rot_err <= reach_tol / robot.leg_length)
    eps = 1e-9 * hi
    return InverseResult(p_star, T.copy(), eq.position.copy(), eq.rotation.copy(), err, rot_err,
                         bool(reachable), bool(converged and eq.converged), it, cost(T),
                         T <= lo + eps, T >= hi - eps, eq, time.perf_counter() - t0)


def _rotation(phi):
    from pcr_core.lie import so3_exp
    return so3_exp(phi)


def _qp_step(S, e, T, lo, hi, W, pretension):
    """Step d of the linearised problem (exact QP):

    min 1/2 (T + d - T_pre)^T W (T + d - T_pre)  s.t.  S d = e,  lo <= T + d <= hi.

    If the equality cannot be met within the bounds, minimise |S d - e|^2 (plus a tiny effort term
    that picks the least-effort step among the closest ones) instead. Returns (d, feasible).
    """
    n = T.size
    C = np.hstack([S.T, np.eye(n), -np.eye(n)])
    b = np.concatenate([e, lo - T, T - hi])
    G = np.diag(W)
    a = -W * (T - pretension)
    try:
        d = quadprog.solve_qp(G, a, C, b, S.shape[0])[0]
        return d, True
    except ValueError:            # constraints inconsistent: the linearised target is out of reach
        pass
    mu = 1e-8 * np.trace(S.T @ S) / max(np.sum(W), 1e-300)
    G = S.T @ S + mu * np.diag(W)
    a = S.T @ e - mu * W * (T - pretension)
    d = quadprog.solve_qp(G, a, C[:, S.shape[0]:], b[S.shape[0]:], 0)[0]
    return d, False
