"""Physics-consistent inverse statics: least-effort tensions that put the platform on a target.

Problem (SI units, base frame)::

    min_T  1/2 sum_j w_j (T_j - T_pre)^2
    s.t.   p(T) = p*                       (platform position at equilibrium)
           [R(T) = R*]                     (optional target orientation)
           max(T_min, T_pre) <= T_j <= T_max

``T_pre`` is a small pretension (default 0.5 N) that keeps every tendon taut; the cost is the
effort above it. n tensions and three coordinates leave n - 3 degrees of redundancy (n - 6 for
a pose target; six for the paper robot's nine tensions): the cost
resolves them. The solver is an SQP: each iteration solves the forward statics (warm-started),
gets ``dp/dT = -[dr/dx]^-1 dr/dT`` from the same Jacobian the forward solver uses (implicit
function theorem), and solves the bounded, equality-constrained QP of the local model exactly
(quadprog, a dual active-set method), within a trust region. The QP's Hessian is the
Lagrangian's (cost plus constraint curvature, by finite differences of the sensitivities),
made positive definite on the constraint null space; the problem is not convex (on-axis targets
have a symmetric saddle and two cheaper twisted minima), so cold starts check the second-order
condition and leave a saddle along its negative curvature. When the linearised target cannot be met
within the bounds the step minimises the remaining position error instead, so an unreachable target
converges to the closest reachable position, flagged ``reachable = False``. Tensions are always
within the bounds; the solver never raises on an unreachable target or a failed iteration.

Pose targets (``orientation``): the constraint is the platform pose, position p* and rotation R*,
the angle error measured as |log(R* R^T)| (the angle of R*^T R). Both enter in units of the leg
length L: the constraint rows are (p - p*) / L and the rotation-error vector, so a reachable pose is
met to the SQP tolerance in position (1e-9 m) and to tolerance / L in angle (3.3e-9 rad for
L = 0.3 m). An unreachable pose converges to the closest pose in the metric
|p - p*|^2 + (L angle)^2: one radian of orientation error weighs as much as L metres of position
error (1 mrad ~ 0.3 mm for the default robot), flagged ``reachable = False``.

Time budget: with ``max_time`` (s) the solve stops at the first check after the budget is spent and
returns its current iterate, a converged forward equilibrium within the bounds (the warm start's when
the tracking step is cut), with ``reachable = False`` and ``timed_out = True``. Checks sit before
each unit of work, so the overrun is at most one: one forward solve, one Hessian refresh (its forward
solves in one batch) or one iteration of the compiled tracking step (which reads the clock itself,
pcr_core.inverse_tracking).

Thin shells (dp/dT's smallest singular value below THIN_RATIO of its largest, e.g. a stiff rod that
barely shortens): a position target whose run ends short, not timed out, gets one restart (after a
clock check) along dp/dT's weakest direction; see :func:`_restarted` and docs/inverse.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import quadprog

from pcr_core.closed_chain import Equilibrium, StateSolution
from pcr_core.errors import PCRInputError
from pcr_core.inverse_tracking import CONVERGED, TIMED_OUT, track
from pcr_core.lie import rotation_from_orientation, so3_exp, so3_log
from pcr_core.tension_vector import PRETENSION_N


@dataclass
class EffortCost:
    """Effort cost 1/2 sum_j w_j (T_j - pretension)^2 (N^2) + 1/2 twist_weight psi^2.

    Tensions are kept >= pretension. ``psi`` (rad) is the platform rotation about the base z axis,
    relative to its rest orientation (a single robot's: its leg's base frame).
    Pure effort minimisation (twist_weight = 0) twists the platform: lowering it by bending the
    legs tangentially is cheaper than compressing them, so on-axis targets have two mirror-image
    minima and the least-effort map jumps between them. The default twist weight (1e5 N^2/rad^2,
    about 30 N^2 per degree) keeps the platform untwisted and the map unique and continuous, at a
    few percent more effort.
    """

    pretension: float = PRETENSION_N  # N
    #: one weight per tension (M,), or one for all (sized to the robot by :meth:`sized`)
    weights: np.ndarray = field(default_factory=lambda: np.ones(1))
    twist_weight: float = 1e5  # N^2 / rad^2

    def __post_init__(self):
        self.weights = np.atleast_1d(np.asarray(self.weights, dtype=float)).reshape(-1).copy()
        if not np.isfinite(self.pretension) or self.pretension < 0:
            raise PCRInputError("pretension must be a finite number >= 0 N")
        if self.weights.size == 0 or not np.all(np.isfinite(self.weights)) or np.any(self.weights <= 0):
            raise PCRInputError("cost weights must be positive finite numbers (one, or one per tension)")
        if not np.isfinite(self.twist_weight) or self.twist_weight < 0:
            raise PCRInputError("twist_weight must be a finite number >= 0 N^2/rad^2")

    def sized(self, m: int) -> "EffortCost":
        """This cost with one weight per tension of an M-tension robot (self if it has them)."""
        if self.weights.size == m:
            return self
        cache = self.__dict__.setdefault("_sized", {})
        if m not in cache:
            if self.weights.size != 1:
                raise PCRInputError(f"cost weights: {self.weights.size} given, the robot has {m} tensions")
            cache[m] = EffortCost(self.pretension, np.full(m, self.weights[0]), self.twist_weight)
        return cache[m]

    def __call__(self, T: np.ndarray, twist: float = 0.0) -> float:
        d = T - self.pretension
        return 0.5 * float(np.dot(self.weights * d, d)) + 0.5 * self.twist_weight * twist**2


#: the dtype of float64 arrays (an identity test is cheaper than ``==``; another byte order takes the
#: general path)
_F64 = np.dtype(np.float64)

#: the default cost, validated once (solve_inverse never modifies its cost)
_DEFAULT_COST = EffortCost()


@dataclass
class InverseResult:
    """Outcome of an inverse query; ``tensions`` are always within the bounds."""

    target: np.ndarray  # (3,) m
    tensions: np.ndarray  # (M,) N
    position: np.ndarray  # (3,) achieved platform position, m
    rotation: np.ndarray  # (3, 3) achieved platform orientation
    error: float  # |position - target|, m
    rotation_error: float  # rad (0 unless a target orientation was given)
    reachable: bool  # the target was met to ``reach_tol``
    converged: bool  # the SQP converged (to the target or to the closest point)
    iterations: int
    cost: float  # effort cost (incl. the twist penalty), N^2
    active_lower: np.ndarray  # (M,) bool, tension at its lower bound
    active_upper: np.ndarray  # (M,) bool, tension at its upper bound
    equilibrium: object  # the forward Equilibrium at ``tensions`` (warm start for the next query)
    solve_time_s: float = 0.0
    hessian: np.ndarray = None  # (M, M) Lagrangian Hessian model (carried to the next tracking query)
    # (nx, 9) d(state)/dT at the answer, or at the start of its last small correction (tracking; carried to
    # the next query)
    sensitivity: np.ndarray = None
    timed_out: bool = False  # the time budget ran out (then reachable is False)

    @property
    def bounds_active(self) -> bool:
        return bool(self.active_lower.any() or self.active_upper.any())

    def to_dict(self) -> dict:
        return {
            "target": self.target.tolist(),
            "tensions": self.tensions.tolist(),
            "position": self.position.tolist(),
            "error_m": self.error,
            "rotation_error_rad": self.rotation_error,
            "reachable": self.reachable,
            "converged": self.converged,
            "iterations": self.iterations,
            "cost": self.cost,
            "active_lower": self.active_lower.tolist(),
            "active_upper": self.active_upper.tolist(),
            "solve_time_s": self.solve_time_s,
            "timed_out": self.timed_out,
        }


def check_max_time(max_time) -> float:
    """A time budget in s: None (no budget) -> inf; otherwise a positive finite number."""
    if max_time is None:
        return np.inf
    try:
        t = float(max_time)
    except (TypeError, ValueError) as exc:
        raise PCRInputError(f"max_time must be a number of seconds: {exc}") from exc
    if not np.isfinite(t) or t <= 0:
        raise PCRInputError(f"max_time must be a positive finite number of seconds, got {max_time!r}")
    return t


def _bounds(robot, cost: EffortCost):
    """The query's tension bounds: (lower (M,) = max(robot's, pretension), upper (M,), and the two
    thresholds (1e-9 x upper inside them) at which a tension counts as at its bound); built once per
    robot and pretension (read-only arrays)."""
    cache = robot.__dict__.setdefault("_inverse_bounds", {})
    key = float(cost.pretension)
    b = cache.get(key)
    if b is None:
        lo_cfg, hi = robot.tension_bounds
        lo = np.minimum(np.maximum(lo_cfg, key), hi)
        eps = 1e-9 * hi
        b = (lo, hi, lo + eps, hi - eps)
        for a in b:
            a.setflags(write=False)
        cache[key] = b
    return b


def check_actuation(robot, pose: bool, what: str = "") -> None:
    """Refuse (PCRInputError, one line) a target with more degrees of freedom than the robot has
    tensions: a pose (6) needs at least 6 tensions, a position (3) at least 3. The line says which
    targets the robot can take; ``what`` names the request (default: the target)."""
    m = robot.n_tensions
    if m >= (6 if pose else 3):
        return
    can = (
        "position targets (3 DOF) only, not a pose"
        if m >= 3
        else "no inverse target (a position needs at least 3 tensions, a pose 6): solve it forward"
    )
    asked = what or f"a {'pose (6 DOF)' if pose else 'position (3 DOF)'} target"
    raise PCRInputError(
        f"the robot has {m} tensions, too few for {asked}"
        + (" (a pose: 6 DOF)" if what and pose else "")
        + f": it can take {can}"
    )


def check_target(target) -> np.ndarray:
    """A target position (3,) in m; NaN/inf or a wrong shape raise PCRInputError."""
    if type(target) is np.ndarray and target.shape == (3,) and target.dtype is _F64:  # the loop's case
        if not all(map(math.isfinite, target.tolist())):
            raise PCRInputError("target contains NaN or inf")
        return target.copy()
    if np.iscomplexobj(target):
        raise PCRInputError("target must be real numbers")
    try:
        p = np.array(target, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PCRInputError(f"target must be 3 numbers (x, y, z in m): {exc}") from exc
    if p.shape != (3,):
        raise PCRInputError(f"target must be 3 numbers (x, y, z in m), got {p.size}")
    if not np.all(np.isfinite(p)):
        raise PCRInputError("target contains NaN or inf")
    return p


@dataclass
class _Problem:
    """One inverse query, validated."""

    p_star: np.ndarray
    R_star: np.ndarray | None
    cost: EffortCost
    lo: np.ndarray
    hi: np.ndarray
    tol: float
    deadline: float = np.inf  # time.perf_counter() value at which the budget runs out

    def __post_init__(self):
        self.cost = self.cost.sized(np.asarray(self.lo).size)

    def out_of_time(self) -> bool:
        return time.perf_counter() > self.deadline


@dataclass
class _Run:
    """State of one SQP run."""

    T: np.ndarray
    sol: object  # StateSolution (closed_chain) at T
    B: np.ndarray  # (M, M) Hessian model of the Lagrangian
    nu: np.ndarray  # equality multipliers (dcost / dconstraint)
    iterations: int = 0
    twist: float = 0.0  # platform rotation about z from the rest at T (rad, _twist)
    twist_grad: np.ndarray = None  # d twist / dT (M,) rad/N
    converged: bool = False
    feasible: bool = True
    timed_out: bool = False


def solve_inverse(
    robot,
    target,
    guess=None,
    orientation=None,
    max_time=None,
    cost: EffortCost | None = None,
    tol: float = 1e-9,
    reach_tol: float = 1e-6,
    max_iter: int = 60,
    second_order: bool = True,
) -> InverseResult:
    """Least-effort tensions placing the platform at ``target`` (3,) m (and at ``orientation``).

    orientation : None, a rotation matrix (3, 3) or a quaternion (x, y, z, w) (normalised; see
            :func:`pcr_core.lie.rotation_from_orientation`).
    max_time : time budget in s (None: none); see the module docstring.

    guess : a previous InverseResult (tracking warm start: its tensions, equilibrium and Hessian
            model), or tensions (n_tensions,) N (e.g. from the ANN), or None (cold: all at the
            pretension).
    tol : position accuracy the SQP converges to (m); reach_tol : a final error above it marks the
          target unreachable (m).
    second_order : on starts without a previous result, check the second-order optimality condition
          at the first KKT point and, at a saddle (e.g. the symmetric solution of an on-axis target,
          where twisting the platform is cheaper than compressing the legs), descend along the
          negative-curvature direction on both sides and keep the cheaper minimum.
    """
    t0 = time.perf_counter()
    p_star = check_target(target)
    budget = check_max_time(max_time)
    R_star = None if orientation is None else rotation_from_orientation(orientation)
    check_actuation(robot, R_star is not None)
    cost = (cost or _DEFAULT_COST).sized(robot.n_tensions)
    bounds = _bounds(robot, cost)
    tracking = isinstance(guess, InverseResult)
    fast = tracking and guess.hessian is not None and guess.converged and not guess.timed_out
    kernel_timed_out = False
    if fast:  # the control loop's case: the compiled iteration first, without the general set-up
        res = _track_answer(robot, p_star, R_star, cost, bounds, float(tol), reach_tol, guess, t0, budget)
        if isinstance(res, InverseResult):
            return res
        kernel_timed_out = res is TIMED_OUT
    lo, hi, lo_eps, hi_eps = bounds
    prob = _Problem(p_star, R_star, cost, lo, hi, float(tol), t0 + budget)
    x_state, B = None, None
    if tracking:
        T, x_state, B = guess.tensions.copy(), guess.equilibrium.state, guess.hessian
    elif guess is not None:
        T = np.array(guess, dtype=float).reshape(-1)
        if T.shape != (robot.n_tensions,) or not np.all(np.isfinite(T)):
            raise PCRInputError(f"guess must be an InverseResult or {robot.n_tensions} finite tensions (N)")
    else:
        T = lo.copy()
    T = np.minimum(np.maximum(T, lo), hi)
    # the compiled iteration fell back above: the quadprog tracking step from the previous solution;
    # cut by the budget: the previous solution, timed out
    run = None
    if kernel_timed_out:
        run = _at_guess(robot, prob, guess, T)
    elif fast:
        run = _track_qp(robot, prob, guess, T)
    if run is None:
        sol = robot.solve_state(T, x_state)
        if not sol.converged[0]:  # bad warm start: fall back to a cold solve
            sol = robot.solve_state(T, None)
        nu0 = np.zeros(3 if R_star is None else 6)
        if B is not None:  # tracking: the previous Hessian model
            run = _sqp(robot, prob, _Run(T, sol, B, nu0), max_iter, refresh=4)
        else:
            run = _cold(robot, prob, T, sol, max_iter, second_order)
    run = _restarted(robot, prob, run, reach_tol, max_iter, second_order)
    eq = robot.equilibrium(run.sol)
    d = eq.position - p_star
    err = math.sqrt(float(d @ d))
    rot_err = 0.0 if R_star is None else float(np.linalg.norm(so3_log(R_star @ eq.rotation.T)))
    reachable = (
        err <= reach_tol and (R_star is None or rot_err <= reach_tol / robot.leg_length) and not run.timed_out
    )
    T = run.T
    return InverseResult(
        p_star,
        T.copy(),
        eq.position.copy(),
        eq.rotation.copy(),
        err,
        rot_err,
        bool(reachable),
        bool(run.converged and eq.converged),
        run.iterations,
        cost(T, run.twist),
        T <= lo_eps,
        T >= hi_eps,
        eq,
        time.perf_counter() - t0,
        hessian=run.B,
        timed_out=run.timed_out,
        sensitivity=None
        if run.sol.state_tension_sensitivity is None
        else run.sol.state_tension_sensitivity[0],
    )


def _cold(robot, prob: _Problem, T: np.ndarray, sol, max_iter: int, second_order: bool) -> _Run:
    """The SQP from tensions ``T`` (N) with no Hessian model, its forward solution ``sol`` known: a
    Gauss-Newton start (Hessian model = the cost's), then the exact Hessian model (and, with
    ``second_order``, the saddle check of :func:`_second_order`)."""
    nu0 = np.zeros(3 if prob.R_star is None else 6)
    g = _constraints(robot, prob, sol)[3]
    run = _sqp(robot, prob, _Run(T, sol, np.diag(prob.cost.weights) + _twist_model(prob, g), nu0), 3)
    if run.feasible and not run.timed_out and prob.out_of_time():
        run.timed_out, run.converged = True, False  # no time left for the exact Hessian model
    elif run.feasible and not run.timed_out:
        run.converged = False
        run = (
            _second_order(robot, prob, run, max_iter)
            if second_order
            else _sqp(robot, prob, _refreshed(robot, prob, run), max_iter, refresh=4)
        )
    elif not (run.converged or run.timed_out):
        run = _sqp(robot, prob, run, max_iter)
    return run


def _restarted(robot, prob: _Problem, run: _Run, reach_tol: float, max_iter: int, second_order: bool) -> _Run:
    """``run``, or where it ended short of a position target on a thin shell, the better of it and one
    restart.

    On a thin shell (dp/dT's smallest singular value below THIN_RATIO of its largest at the end) a
    step's normal part is out of all proportion to its tangential one, and the iteration can end
    microns off a reachable target, in a local minimum of the position error at the bounds (Till's
    rod: every tendon pulled hard, the rod compressed past the target). The restart starts halfway
    from the end to the tension box's face along dp/dT's weakest direction, the way that lowers the
    effort: the same tangential position, the normal one moved back. Only one, only when the run
    ended (not timed out) farther than ``reach_tol`` (m) from a position target, and only when the
    budget's clock check before it finds time left (else the answer is timed out). A well-conditioned
    robot never restarts; an unreachable target is solved at most twice."""
    if run.timed_out or prob.R_star is not None or _error(robot, prob, run) <= reach_tol:
        return run
    _, sv, Vt = np.linalg.svd(run.sol.sensitivity(0)[robot.layout.p])
    if not sv[-1] < THIN_RATIO * sv[0]:
        return run
    v = Vt[sv.size - 1]  # the weakest direction in tension space (the rows after it: dp/dT's null space)
    v = v if v @ (prob.cost.weights * (run.T - prob.cost.pretension)) < 0 else -v
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.where(v < 0, (prob.lo - run.T) / v, np.where(v > 0, (prob.hi - run.T) / v, np.inf))
    T = np.clip(run.T + 0.5 * float(reach.min()) * v, prob.lo, prob.hi)
    if np.array_equal(T, run.T):  # already at the face: nowhere to restart from
        return run
    if prob.out_of_time():
        run.timed_out, run.converged = True, False
        return run
    sol = robot.solve_state(T, None)
    if not sol.converged[0]:
        return run
    again = _cold(robot, prob, T, sol, max_iter, second_order)
    again.iterations += run.iterations
    if again.timed_out:  # the closer equilibrium of the two, timed out
        best = run if _error(robot, prob, run) <= _error(robot, prob, again) else again
        best.timed_out, best.converged = True, False
        return best
    return again if _error(robot, prob, again) < _error(robot, prob, run) else run


def _error(robot, prob: _Problem, run: _Run) -> float:
    """|p - p*| (m) at the run's equilibrium."""
    d = prob.p_star - run.sol.x[0][robot.layout.p]
    return float(np.sqrt(d @ d))


def _constraints(robot, prob: _Problem, sol, i=0):
    """Constraint Jacobian S (m, n_tensions) and error e (m,) in units of leg length at solution
    row i, the platform twist psi (rad, rotation about base z from the rest, :func:`_twist`) and
    d psi / dT (n_tensions,)."""
    x = sol.x[i]
    lay = robot.layout
    dx_dT = sol.sensitivity(i)
    S, e = dx_dT[lay.p], prob.p_star - x[lay.p]
    L = robot.leg_length
    phi = x[lay.r]
    if prob.R_star is not None:
        Rp = so3_exp(phi)
        S = np.vstack([S, dx_dT[lay.r] * L])
        e = np.concatenate([e, so3_log(prob.R_star @ Rp.T) * L])
    # world-frame increments dtheta change psi as dpsi = dtheta_z (small tilts; the rest turns about z)
    return S / L, e / L, _twist(robot, phi), dx_dT[lay.r][2].copy()


def _rest_inverse(robot):
    """R_rest^T (3, 3) of the platform's rest orientation (``robot.rest_rotation``: the identity for a
    platform, a single robot's leg base frame), or None when it is the identity; once per robot."""
    cache = robot.__dict__
    if "_inverse_rest" not in cache:
        R = getattr(robot, "rest_rotation", None)
        rest = None if R is None or np.array_equal(R, np.eye(3)) else np.ascontiguousarray(np.asarray(R).T)
        cache["_inverse_rest"] = rest
    return cache["_inverse_rest"]


def _twist(robot, phi) -> float:
    """The platform twist psi (rad) at rotation vector ``phi`` (base frame): its rotation about base z
    relative to the rest orientation, the z component of log(R_rest^T exp(phi)) (``phi[2]`` itself for
    a rest at the identity). A single robot whose leg stands at ``base_angle_deg`` is thus untwisted at
    rest, and the robot turned about z is the same problem turned."""
    rest = _rest_inverse(robot)
    if rest is None:
        return float(phi[2])
    return float(so3_log(rest @ so3_exp(np.asarray(phi, float)))[2])


#: a thin shell: dp/dT's smallest singular value below this fraction of its largest (as
#: pcr_core.workspace.THIN_RATIO; Till's steel rod: 2.6e-4, every other example robot 0.098-0.49)
THIN_RATIO = 1e-2

#: placeholder rotation of position-only queries and of a rest at the identity (never read by the kernel)
_NO_ROTATION = np.eye(3)


def _track_layout(robot):
    """The robot's constants of :func:`_track_answer`, derived once per robot: (nx, M, the shape
    (nx, M) of dx/dT, the state's platform position slice, the transposed rest rotation and whether
    it is not the identity)."""
    c = robot.__dict__.get("_track_layout")
    if c is None:
        rest = _rest_inverse(robot)
        nx, m = robot.nx, robot.n_tensions
        rest_T = _NO_ROTATION if rest is None else rest
        c = (nx, m, (nx, m), robot.layout.p, rest_T, rest is not None)
        robot._track_layout = c
    return c


def _track_answer(
    robot,
    p_star,
    R_star,
    cost: EffortCost,
    bounds,
    tol: float,
    reach_tol: float,
    guess: InverseResult,
    t0: float,
    budget: float = math.inf,
    max_iter: int = 6,
):
    """solve_inverse's tracking path without its general set-up: one call of the compiled KKT-Newton
    iteration (pcr_core.inverse_tracking) from the previous answer ``guess`` (its equilibrium, Hessian model,
    active set and, when carried, dx/dT), the InverseResult built from the kernel's outputs (cost and
    errors included). None when the kernel falls back (solve_inverse then runs the quadprog iteration
    and the SQP), TIMED_OUT when it ran out of the ``budget`` (s from ``t0``, perf_counter)."""
    eq = guess.equilibrium
    if eq.jacobian is None or guess.hessian is None:
        return None
    lo, hi, lo_eps, hi_eps = bounds
    nx, m, x_shape, p_slice, rest, has_rest = _track_layout(robot)
    x, T = eq.state.copy(), guess.tensions.copy()  # T: clipped to [lo, hi] by the kernel
    X0 = guess.sensitivity
    has_X0 = X0 is not None and X0.shape == x_shape
    if has_X0:  # the start's Jacobians are not read (dx/dT is known): fresh arrays for the answer's
        # (the kernel is compiled for C-contiguous arrays only: nothing compiles after start-up)
        X0 = np.ascontiguousarray(X0)
        J, D = np.empty((nx, nx)), np.empty(x_shape)
    else:
        J, D = eq.jacobian.copy(), eq.tension_jacobian.copy()
    has_R = R_star is not None
    out, X, R = np.empty(6), np.empty(x_shape), np.empty((3, 3))
    status = track(
        robot.kernel_arrays,
        robot.row_scale,
        robot.tol,
        x,
        T,
        J,
        D,
        np.ascontiguousarray(guess.hessian),
        cost.weights,
        float(cost.pretension),
        float(cost.twist_weight),
        p_star,
        R_star if has_R else _NO_ROTATION,
        has_R,
        robot.leg_length,
        lo,
        hi,
        guess.active_lower,
        guess.active_upper,
        tol,
        max_iter,
        out,
        float(eq.residual_norm),
        X0 if has_X0 else X,
        has_X0,
        X,
        R,
        max(0.0, t0 + budget - time.perf_counter()) if math.isfinite(budget) else math.inf,
        rest,
        has_rest,
    )
    if status != CONVERGED:
        return TIMED_OUT if status == TIMED_OUT else None
    if has_X0 and out[0] == 0:  # converged at the start (an unchanged target): J, D were not written
        J, D = eq.jacobian, eq.tension_jacobian
    res_norm = float(out[1])
    forces, moments = robot.layout.tip_loads(x)  # copies
    position = x[p_slice]
    answer = Equilibrium(
        T,
        position.copy(),
        R,
        forces,
        res_norm <= robot.tol,
        0,
        res_norm,
        x,
        0.0,
        J,
        D,
        moments,
    )
    err, rot_err = float(out[4]), float(out[5])
    reachable = err <= reach_tol and (not has_R or rot_err <= reach_tol / robot.leg_length)
    return InverseResult(
        p_star,
        T.copy(),
        position.copy(),
        R.copy(),
        err,
        rot_err,
        bool(reachable),
        answer.converged,
        int(out[0]),
        float(out[3]),
        T <= lo_eps,
        T >= hi_eps,
        answer,
        time.perf_counter() - t0,
        guess.hessian,
        X,
    )


def _state_solution(robot, state, tensions, jacobian, tension_jacobian, residual, residual_norm: float):
    """A linearisation known here (the previous answer's Jacobians) as a one-row StateSolution of
    ``robot``; ``converged`` from ``residual_norm`` (max |scaled residual|)."""
    norm = float(residual_norm)
    norm = norm if np.isfinite(norm) else np.inf
    return StateSolution(
        np.asarray(state, float)[None],
        np.array([norm <= robot.tol]),
        np.zeros(1, dtype=np.int64),
        np.array([norm]),
        np.asarray(jacobian, float)[None],
        np.asarray(tension_jacobian, float)[None],
        np.asarray(tensions, float)[None],
        np.asarray(residual, dtype=float)[None],
        model=robot.kernel_model,
    )


def _at_guess(robot, prob: _Problem, guess: InverseResult, T: np.ndarray) -> _Run | None:
    """The previous answer ``guess`` as a timed-out run at tensions ``T`` (its equilibrium, no new
    work), or None when ``T`` is not the guess's (bounds changed since: no equilibrium known at T)."""
    eq = guess.equilibrium
    if eq.jacobian is None or not np.array_equal(T, guess.tensions):
        return None
    sol = _state_solution(
        robot, eq.state, T, eq.jacobian, eq.tension_jacobian, np.zeros(robot.nx), float(eq.residual_norm)
    )
    nu0 = np.zeros(3 if prob.R_star is None else 6)
    twist = _twist(robot, np.asarray(eq.state)[robot.layout.r])
    return _Run(T.copy(), sol, guess.hessian, nu0, twist=twist, timed_out=True)


def _track_qp(robot, prob: _Problem, guess: InverseResult, T: np.ndarray, max_iter: int = 6):
    """Tracking step: Newton on the KKT system of equilibrium + target + least effort, moving the
    state and the tensions together (no inner forward solve), the Lagrangian Hessian in tension
    space modelled by the previous query's ``B``.

    At (x, T): dx = -J^-1 r + X dT with X = -J^-1 dr/dT (one compiled linearisation: evaluation,
    block factorisation, ten right-hand sides);
    the bounded QP of :func:`_qp_step` on the linearised target S dT = e - dp(-J^-1 r) gives dT; then
    x <- x (+) dx, T <- T + dT and the residual is re-linearised (one evaluation). A fixed point
    has r = 0, p = p* and the KKT stationarity of the SQP, so the optimum is the SQP's. Starting at
    the previous equilibrium the first iteration needs no evaluation (its Jacobians are kept).
    Returns None (the caller falls back to the SQP) when the linearised target is out of reach,
    the equilibrium residual does not decrease, or ``max_iter`` iterations do not converge.
    """
    lay, L = robot.layout, robot.leg_length
    W, Tp, k = prob.cost.weights, prob.cost.pretension, prob.cost.twist_weight
    eq = guess.equilibrium
    if eq.jacobian is None:
        return None
    T_start = T
    x, B = eq.state.copy(), guess.hessian
    X, dxr = robot.state_sensitivity(eq.jacobian, eq.tension_jacobian), np.zeros(robot.nx)
    res_norm = float(eq.residual_norm)
    lin = _state_solution(robot, x, T, eq.jacobian, eq.tension_jacobian, np.zeros(robot.nx), res_norm)
    for it in range(max_iter + 1):
        # X = dx/dT, dxr = -J^-1 r: the Newton correction of the equilibrium
        # e0: the error at the current state (position, L x angle), e: after the Newton correction
        e0 = prob.p_star - x[lay.p]
        S, e = X[lay.p], e0 - dxr[lay.p]
        if prob.R_star is not None:
            rot = so3_log(prob.R_star @ so3_exp(x[lay.r]).T)
            S = np.vstack([S, X[lay.r] * L])
            e = np.concatenate([e, (rot - dxr[lay.r]) * L])
            e0 = np.concatenate([e0, rot * L])
        S, e, e0 = S / L, e / L, e0 / L
        twist, twist_grad = _twist(robot, x[lay.r]) + float(dxr[lay.r][2]), X[lay.r][2].copy()
        grad = W * (T - Tp) + k * twist * twist_grad
        step, nu, feasible = _qp_step(B, grad, S, e, T, prob.lo, prob.hi)
        if not feasible:
            return None
        size = np.max(np.abs(step))
        err = float(np.sqrt(e0 @ e0)) * L
        gain = -(grad @ step + 0.5 * step @ B @ step)
        if (
            res_norm <= robot.tol
            and err <= prob.tol
            and (size <= 1e-7 * prob.hi[0] or gain <= 1e-10 * max(prob.cost(T, twist), 1.0))
        ):
            return _Run(T, lin, B, nu, iterations=it, twist=twist, twist_grad=twist_grad, converged=True)
        if it == max_iter:
            return None
        if prob.out_of_time():  # the iterate is no equilibrium: the start, timed out
            return _at_guess(robot, prob, guess, T_start)
        T = np.clip(T + step, prob.lo, prob.hi)
        x = robot.retract(x[None], (dxr + X @ step)[None], np.ones(1))[0]
        lin = robot.linearise(x, T)
        new_norm = float(lin.residual_norm[0])
        if not np.isfinite(new_norm) or (it > 0 and new_norm > max(res_norm, robot.tol)):
            return None
        res_norm = new_norm
        X, dxr = lin.state_tension_sensitivity[0], lin.newton_step[0]
    return None


def _twist_model(prob: _Problem, g):
    """Gauss-Newton Hessian of the twist penalty: k g g^T."""
    return prob.cost.twist_weight * np.outer(g, g)


def _sqp(robot, prob: _Problem, run: _Run, max_iter: int, refresh: int = 0, max_step: float = 5.0) -> _Run:
    """SQP iterations from ``run``: an exact bounded QP per step on the Hessian model ``run.B``,
    steps limited to ``max_step`` N (a trust region; the statics is smooth and mildly nonlinear),
    and (``refresh`` > 0) the Hessian model recomputed when ``refresh`` steps have not converged."""
    W, Tp, k = prob.cost.weights, prob.cost.pretension, prob.cost.twist_weight
    S, e, run.twist, run.twist_grad = _constraints(robot, prob, run.sol)
    last_err, since_refresh = np.inf, 0
    for _ in range(max_iter):
        grad = W * (run.T - Tp) + k * run.twist * run.twist_grad
        step, nu, feasible = _qp_step(run.B, grad, S, e, run.T, prob.lo, prob.hi)
        run.feasible, run.nu = feasible, nu
        err = float(np.linalg.norm(e)) * robot.leg_length  # pose: position + L x angle
        size = np.max(np.abs(step))
        # converged: on target with no worthwhile effort decrease left (flat directions of the
        # cost need not be resolved further), or at the closest point of an unreachable target
        gain = -(grad @ step + 0.5 * step @ run.B @ step)
        if (
            (
                err <= prob.tol
                and (size <= 1e-7 * prob.hi[0] or gain <= 1e-10 * max(prob.cost(run.T, run.twist), 1.0))
            )
            or (size <= 1e-7 * prob.hi[0] and (not feasible or err >= last_err * 0.999))
            or (
                not feasible
                and last_err - err < max(1e-9, 1e-6 * err)
                and _model_error(S, step, e, robot.leg_length) > _CLOSER * err
            )
        ):  # closest point (no decrease, and the local model sees none either)
            run.converged = True
            break
        if prob.out_of_time():
            run.timed_out, run.converged = True, False
            break
        last_err = min(last_err, err)
        step *= min(1.0, max_step / max(size, 1e-300))
        # halve the step while the forward statics fails to converge and, out of reach (the step
        # minimises the remaining error), while the error does not decrease
        for _ in range(8):
            if prob.out_of_time():  # each trial is a forward solve: the budget is checked before each
                run.timed_out, run.converged = True, False
                break
            T_new = np.clip(run.T + step, prob.lo, prob.hi)
            new = robot.solve_state(T_new, run.sol)  # first-order predictor start
            if new.converged[0]:
                S_new, e_new, tw, tw_grad = _constraints(robot, prob, new)
                if feasible or np.linalg.norm(e_new) < np.linalg.norm(e):
                    break
            step = 0.5 * step
        else:
            run.converged = not feasible  # no decrease left: the closest reachable point
            break
        if run.timed_out:
            break
        run.T, run.sol = T_new, new
        S, e, run.twist, run.twist_grad = S_new, e_new, tw, tw_grad
        run.iterations += 1
        since_refresh += 1
        if refresh and since_refresh >= refresh and not prob.out_of_time():
            run.B = _positive_model(_lagrangian_hessian(robot, prob, run), S)
            since_refresh = 0
    return run


#: an out-of-reach step that did not decrease the error ends the SQP (the closest point) unless its
#: linearised error is below this fraction of the error: then the model still sees the target (on a
#: thin shell an SQP step can overshoot the shell's normal and the next step be nearly, not exactly,
#: feasible), and the iteration goes on
_CLOSER = 0.5


def _model_error(S, step, e, scale: float) -> float:
    """|S step - e| x scale: the error the linearised constraints predict after ``step`` (m)."""
    r = S @ step - e
    return float(np.sqrt(r @ r)) * scale


def _lagrangian_hessian(robot, prob: _Problem, run: _Run, h: float = 1e-3) -> np.ndarray:
    """W + k g g^T - d(S^T nu)/dT: the twist penalty by Gauss-Newton, the constraint curvature by
    forward differences of the implicit-function sensitivities (one solve per tension)."""
    T = run.T
    m = T.size
    Tp = T[None, :] + h * np.eye(m)
    Tp = np.where(Tp > prob.hi, T[None, :] - h * np.eye(m), Tp)  # stay inside the box
    dh = (Tp - T[None, :]).sum(axis=1)
    batch = robot.solve_states(Tp, np.repeat(run.sol.x, m, axis=0))
    S0, _, _, g0 = _constraints(robot, prob, run.sol)
    H = np.diag(prob.cost.weights).astype(float) + _twist_model(prob, g0)
    for j in range(m):
        Sj, _, _, _ = _constraints(robot, prob, batch, j)
        H[:, j] -= (Sj - S0).T @ run.nu / dh[j]
    return 0.5 * (H + H.T)


def _refreshed(robot, prob: _Problem, run: _Run) -> _Run:
    S = _constraints(robot, prob, run.sol)[0]
    run.B = _positive_model(_lagrangian_hessian(robot, prob, run), S)
    return run


def _second_order(robot, prob: _Problem, run: _Run, max_iter: int) -> _Run:
    """Converge with the exact Hessian model; at a saddle of the Lagrangian (negative curvature in
    the null space of the active constraints) descend along that direction on both sides and keep
    the cheaper minimum."""
    if prob.out_of_time():
        run.timed_out = True
        return run
    H = _lagrangian_hessian(robot, prob, run)
    S = _constraints(robot, prob, run.sol)[0]
    B = _positive_model(H, S)
    free = (run.T > prob.lo + 1e-9) & (run.T < prob.hi - 1e-9)
    w0 = np.inf
    if free.sum() > S.shape[0]:
        Sf = S[:, free]
        Z = np.linalg.svd(Sf)[2][Sf.shape[0] :].T  # null space of S_free
        w, V = np.linalg.eigh(Z.T @ H[np.ix_(free, free)] @ Z)
        w0 = w[0]
    if not w0 < -1e-6 * np.max(prob.cost.weights):
        run.B = B
        return _sqp(robot, prob, run, max_iter, refresh=4)
    v = np.zeros(run.T.size)
    v[free] = Z @ V[:, 0]
    best = None
    for sign in (1.0, -1.0):
        if prob.out_of_time():  # each side starts with a forward solve: the budget is checked before
            (run if best is None else best).timed_out = True
            return run if best is None else best
        T0 = np.clip(run.T + sign * v / np.max(np.abs(v)), prob.lo, prob.hi)
        sol = robot.solve_state(T0, run.sol.x[0])
        if not sol.converged[0]:
            continue
        cand = _sqp(robot, prob, _Run(T0, sol, B.copy(), run.nu.copy(), run.iterations), max_iter, refresh=4)
        if cand.timed_out:  # out of time: the better of what we have
            (cand if best is None else best).timed_out = True
            return cand if best is None else best
        if (
            cand.converged
            and cand.feasible
            and (best is None or prob.cost(cand.T, cand.twist) < prob.cost(best.T, best.twist))
        ):
            best = cand
    if best is None:
        run.B = B
        return _sqp(robot, prob, run, max_iter, refresh=4)
    return best


def _positive_model(H, S, floor=1e-3):
    """A positive definite Hessian model from H: null-space eigenvalues clipped to ``floor``,
    plus an augmented-Lagrangian term c S^T S (which leaves the equality-constrained step alone)."""
    Z = np.linalg.svd(S)[2][S.shape[0] :].T
    w, V = np.linalg.eigh(Z.T @ H @ Z)
    fl = floor * np.max(np.abs(np.diag(H)))
    B = H + Z @ V @ np.diag(np.maximum(w, fl) - w) @ V.T @ Z.T
    Sn = S / np.linalg.norm(S, axis=1, keepdims=True)
    c = fl
    for _ in range(40):
        Bc = B + c * Sn.T @ Sn
        if np.linalg.eigvalsh(Bc)[0] > 0.1 * fl:
            return 0.5 * (Bc + Bc.T)
        c *= 4.0
    return np.diag(np.diag(np.abs(H)) + fl)


_BOUND_BLOCKS = {}

#: a position target's out-of-reach step weighs its effort term by 1e-8 of min(trace(S'S), this x the
#: smallest squared singular value of S): the trace where dp/dT is well conditioned (the smallest
#: singular value at least 1e-2 of the largest, every example robot but a thin shell: the same step
#: as with the trace alone), the weakest direction on a thin shell
_WEAK_DIRECTION_SCALE = 1e5


def _well_conditioned(S) -> bool:
    """_WEAK_DIRECTION_SCALE x the smallest eigenvalue of S S^T (3, 3) is surely >= its trace, from
    the determinant alone (no decomposition): the smallest eigenvalue is >= 4 det / trace^2."""
    (a, b, c), (_, d, e), (_, _, f) = (S @ S.T).tolist()
    tr = a + d + f
    det = a * (d * f - e * e) - b * (b * f - c * e) + c * (b * e - c * d)
    return 4.0 * _WEAK_DIRECTION_SCALE * det >= tr**3


def _bound_block(n: int) -> np.ndarray:
    """[I, -I] (n, 2n): the bound constraints' columns of the QP (cached)."""
    if n not in _BOUND_BLOCKS:
        _BOUND_BLOCKS[n] = np.hstack([np.eye(n), -np.eye(n)])
    return _BOUND_BLOCKS[n]


def _qp_step(B, grad, S, e, T, lo, hi):
    """Step d of the QP model of the problem (exact, quadprog)::

        min 1/2 d^T B d + grad^T d   s.t.  S d = e,  lo <= T + d <= hi

    Returns (d, nu, feasible) with nu the equality multipliers. If the linearised target cannot be
    met within the bounds, minimise |S d - e|^2 (plus a tiny effort term that picks the least-effort
    step among the closest ones) instead.
    """
    n, m = T.size, S.shape[0]
    C = np.empty((n, m + 2 * n))
    C[:, :m] = S.T
    C[:, m:] = _bound_block(n)
    b = np.concatenate([e, lo - T, T - hi])
    try:
        sol = quadprog.solve_qp(B, -grad, C, b, m)
        return sol[0], sol[4][:m].copy(), True
    except ValueError:  # constraints inconsistent: the linearised target is out of reach
        pass
    StS = S.T @ S
    mu_trace = 1e-8 * np.trace(StS) / max(np.trace(B), 1e-300)
    mu = mu_trace
    if m == 3 and not _well_conditioned(S):  # a position target: the effort term far below the weakest
        # direction's |S d|^2 (on a thin shell, the normal: 1e-8 of the trace would match it and stop
        # the step short of the shell)
        weakest = np.linalg.svd(S, compute_uv=False)[-1] ** 2
        mu = max(min(1.0, _WEAK_DIRECTION_SCALE * weakest / max(np.trace(StS), 1e-300)), 1e-10) * mu_trace
    while mu < mu_trace:  # raised where |S d|^2 + mu d'Bd is not numerically positive definite
        try:
            d = quadprog.solve_qp(StS + mu * B, S.T @ e - mu * grad, C[:, m:], b[m:], 0)[0]
            return d, np.zeros(m), False
        except ValueError:
            mu *= 100.0
    d = quadprog.solve_qp(StS + mu_trace * B, S.T @ e - mu_trace * grad, C[:, m:], b[m:], 0)[0]
    return d, np.zeros(m), False
