"""Excitation plans: platform targets chosen so that a recording identifies the parameters.

Candidates: targets drawn from the reachable workspace (the platform positions of random tension
vectors in the robot's tension box, drawn towards its faces, Beta(0.3, 0.3)), each answered by the
physics inverse (least effort, what inverse_node commands in physics mode). At each candidate's
equilibrium the scaled pose sensitivity J_i (rows mm: position, and orientation times
``rotation_length``; columns per typical change of each parameter,
:mod:`pcr_core.calibration_sensitivity`). Greedy D-optimal selection: start from a small multiple of
the identity, then repeatedly add the candidate that maximises log det(M + J_i^T J_i) (by the
determinant lemma, log det(I + J_i M^-1 J_i^T)) until ``n`` are chosen; they are then ordered as a
nearest-neighbour tour from the rest position (short moves).

The waypoints file: x,y,z rows (m, base frame) for trajectory_node's ``waypoints_file``, each target
repeated ``ceil(dwell * rate_hz)`` times (one row per setpoint at ``rate_hz``) so the plant settles
before the next one.
"""

from __future__ import annotations

import math

import numpy as np

from pcr_core.calibration_params import values_of
from pcr_core.calibration_sensitivity import PoseModel
from pcr_core.errors import PCRInputError

#: trajectory_node's default setpoint rate (Hz) and the default dwell per target (s)
DEFAULT_RATE_HZ = 50.0
DEFAULT_DWELL_S = 0.5


def candidate_targets(robot, n: int, rng, max_fraction: float = 0.6) -> np.ndarray:
    """Reachable platform positions (k <= n, 3) m: equilibria of tensions drawn in the lower
    ``max_fraction`` of each tendon's range, towards the faces (Beta(0.3, 0.3))."""
    lo, hi = (np.asarray(b, float) for b in robot.tension_bounds)
    T = lo + (hi - lo) * max_fraction * rng.beta(0.3, 0.3, size=(n, robot.n_tensions))
    b = robot.solve_batch(T)
    return b.positions[b.converged]


def inverse_states(robot, targets, progress: bool = False, workers: int = 1):
    """(tensions (k, M) N, states (k, nx), kept indices (k,)) of the physics inverse of each target
    (least effort), warm-started from the previous answer; unreachable targets are left out. With
    ``workers`` > 1 the targets are split into chunks solved in worker processes
    (:func:`pcr_core.executors.open_executor`)."""
    if workers > 1 and len(targets) >= 2 * workers:
        return _inverse_parallel(robot.config, targets, workers, progress)
    rows = range(len(targets))
    if progress:
        from tqdm import tqdm

        rows = tqdm(rows, desc="plan: inverse of candidates", unit="target", leave=False)
    T, X, keep = [], [], []
    guess = None
    for i in rows:
        r = robot.inverse(targets[i], guess=guess)
        ok = (
            bool(r.converged)
            and bool(getattr(r, "reachable", True))
            and float(np.max(np.abs(r.error))) < 1e-6
        )
        if ok:
            T.append(r.tensions)
            X.append(r.equilibrium.state)
            keep.append(i)
            guess = r
    if not keep:
        raise PCRInputError("no reachable candidate targets: check the robot's tension bounds")
    return np.array(T), np.array(X), np.array(keep)


def _inverse_chunk(config, targets, offset):
    """Worker task: the inverse of a chunk of targets -> (offset, tensions, states, kept indices)."""
    from pcr_core.closed_chain import ParallelRobot

    try:
        T, X, keep = inverse_states(ParallelRobot(config), targets)
    except PCRInputError:  # no reachable target in this chunk
        return offset, None, None, np.zeros(0, dtype=int)
    return offset, T, X, keep


def _inverse_parallel(config, targets, workers: int, progress: bool):
    from pcr_core.executors import open_executor, results_as_completed

    executor, close, _, n = open_executor(workers)
    chunks = np.array_split(np.arange(len(targets)), 4 * (n or workers))
    tasks = [(_inverse_chunk, (config, targets[c], int(c[0]))) for c in chunks if c.size]
    parts = []
    try:
        done = results_as_completed(executor, tasks)
        if progress:
            from tqdm import tqdm

            done = tqdm(done, total=len(tasks), desc="plan: inverse of candidates", unit="chunk", leave=False)
        parts = [p for p in done if p[1] is not None]
    finally:
        close()
    if not parts:
        raise PCRInputError("no reachable candidate targets: check the robot's tension bounds")
    parts.sort(key=lambda p: p[0])
    T = np.concatenate([p[1] for p in parts])
    X = np.concatenate([p[2] for p in parts])
    keep = np.concatenate([p[3] + p[0] for p in parts])
    return T, X, keep


def scaled_sensitivities(config, params, tensions, states, rotation_length: float | None) -> np.ndarray:
    """J (k, rows, P): position (mm) [and orientation x rotation_length (mm)] per typical change."""
    model = PoseModel(config, params, tensions)
    v = np.array(values_of(config, params))
    dp, dr = model.pose_sensitivity(v, states)
    s = np.array([p.scale for p in params])[None, None, :] / 1e-3
    J = dp * s
    if rotation_length:
        J = np.concatenate([J, dr * s * rotation_length], axis=1)
    return J


def greedy_d_optimal(J: np.ndarray, n: int, ridge: float = 1e-6) -> list[int]:
    """Indices of ``n`` candidates (rows of J (k, r, P)) chosen greedily for the largest
    log det of the information matrix."""
    k, _, P = J.shape
    if n > k:
        raise PCRInputError(f"--n {n}: only {k} reachable candidates; raise --candidates")
    info = np.einsum("krp,krq->pq", J, J)
    M = ridge * max(float(np.trace(info)) / P, 1e-30) * np.eye(P)
    chosen: list[int] = []
    left = np.ones(k, dtype=bool)
    for _ in range(n):
        Minv = np.linalg.inv(M)
        A = np.einsum("krp,pq,ksq->krs", J, Minv, J)
        gain = np.linalg.slogdet(np.eye(J.shape[1])[None] + A)[1]
        gain[~left] = -np.inf
        i = int(np.argmax(gain))
        chosen.append(i)
        left[i] = False
        M = M + J[i].T @ J[i]
    return chosen


def tour(points: np.ndarray, start: np.ndarray) -> list[int]:
    """Nearest-neighbour order of ``points`` (n, 3) from ``start`` (3,)."""
    left = list(range(len(points)))
    order, here = [], np.asarray(start, float)
    while left:
        d = [np.linalg.norm(points[i] - here) for i in left]
        i = left.pop(int(np.argmin(d)))
        order.append(i)
        here = points[i]
    return order


def plan(
    config,
    params,
    n: int,
    *,
    n_candidates: int | None = None,
    seed: int = 0,
    orientation: bool = True,
    rotation_length: float | None = None,
    progress: bool = False,
    workers: int = 1,
) -> dict:
    """``n`` excitation targets for ``params`` (module docstring): {"targets" (n, 3) m in tour
    order, "tensions" (n, M) N the inverse's commands, "log_det", "singular_values" of the plan's
    scaled sensitivity matrix, "candidates"}."""
    from pcr_core.closed_chain import ParallelRobot

    if n < 1:
        raise PCRInputError(f"--n must be >= 1, got {n}")
    n_candidates = int(n_candidates or max(4 * n, 200))
    if n_candidates < n:
        raise PCRInputError(f"--candidates {n_candidates} must be >= --n {n}")
    robot = ParallelRobot(config)
    rng = np.random.default_rng(seed)
    targets = candidate_targets(robot, n_candidates, rng)
    T, X, keep = inverse_states(robot, targets, progress, workers)
    if rotation_length is None:
        rotation_length = (
            float(np.mean([leg.platform_radius for leg in config.leg_specs()])) or config.leg_length
        )
    J = scaled_sensitivities(config, params, T, X, rotation_length if orientation else None)
    chosen = greedy_d_optimal(J, n)
    pts = targets[keep][chosen]
    order = tour(pts, robot.rest_position)
    sel = [chosen[i] for i in order]
    Jp = J[sel].reshape(-1, J.shape[2])
    sv = np.linalg.svd(Jp, compute_uv=False)
    return {
        "targets": targets[keep][sel],
        "tensions": T[sel],
        "log_det": float(np.linalg.slogdet(Jp.T @ Jp)[1]),
        "singular_values": sv.tolist(),
        "candidates": int(len(keep)),
    }


def waypoint_rows(targets: np.ndarray, dwell_s: float = DEFAULT_DWELL_S, rate_hz: float = DEFAULT_RATE_HZ):
    """(rows (n * k, 3), k): each target repeated k = ceil(dwell_s * rate_hz) times."""
    if not (dwell_s > 0 and rate_hz > 0):
        raise PCRInputError(f"--dwell and --rate-hz must be > 0, got {dwell_s}, {rate_hz}")
    k = max(1, math.ceil(dwell_s * rate_hz - 1e-9))
    return np.repeat(np.asarray(targets, float), k, axis=0), k


def write_waypoints(path, targets, dwell_s=DEFAULT_DWELL_S, rate_hz=DEFAULT_RATE_HZ, comment: str = ""):
    """Write the plan as trajectory_node's waypoints CSV (``#`` comment lines, header x,y,z)."""
    from pcr_core.cli.common import write_atomically

    rows, k = waypoint_rows(targets, dwell_s, rate_hz)
    head = [f"# {line}" for line in comment.splitlines() if line]
    head.append(f"# {len(targets)} targets, each repeated {k} rows ({dwell_s:g} s at {rate_hz:g} Hz)")
    text = "\n".join([*head, "x,y,z", *(f"{x!r},{y!r},{z!r}" for x, y, z in rows.tolist())]) + "\n"
    return write_atomically(path, lambda tmp: tmp.write_text(text))
