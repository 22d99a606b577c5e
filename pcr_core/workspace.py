"""Reachable workspace of the platform for the tension bounds: boundary, volume, membership.

The set of equilibrium platform positions over the tension box is estimated from

- support points: for each of ``n_directions`` unit directions u, the tensions maximising
  u . p(T) over the box (a vertex of the box, found by iterating T_j = T_max if (dp/dT^T u)_j > 0
  else T_min with the implicit-function sensitivities until it stops changing), and
- random tensions drawn towards the faces and corners of the box (Beta(0.3, 0.3)),

then the convex hull of all positions (scipy.spatial). The hull is exact on its support points; a
non-convex dent in the true set would be covered by it, so "inside the hull" is a fast pre-check
and the physics inverse has the final word (it reports ``reachable``).

Margin convention (the same as the ANN's :class:`pcr_core.learning.workspace.TrainingDomain`):
``signed_distance`` is < 0 inside the hull; a point is inside "with margin m" where its signed
distance is <= m, so m > 0 grows the hull (a tolerance) and m < 0 shrinks it (draws strictly inside).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from pcr_core.errors import PCRInputError
from pcr_core.tension_vector import PRETENSION_N

FORMAT = "pcr-workspace-1"
#: default lower tension bound of the workspace: the inverse's pretension floor (N)
DEFAULT_MIN_TENSION = PRETENSION_N


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly uniform unit vectors (n, 3)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=-1)


@dataclass
class ReachableWorkspace:
    """Convex-hull model of the platform positions the robot can reach (m, base frame)."""

    points: np.ndarray  # (M, 3) sampled equilibrium positions
    tensions: np.ndarray  # (K, M) their tensions (M: the robot's number of tendons)
    fingerprint: str  # robot fingerprint this workspace belongs to
    metadata: dict

    def __post_init__(self):
        self.hull = ConvexHull(self.points)
        eq = self.hull.equations  # unit normals n, offsets c: n.p + c <= 0
        self._normals, self._offsets = np.ascontiguousarray(eq[:, :3]), np.ascontiguousarray(eq[:, 3])

    def __getstate__(self):  # the hull is rebuilt (scipy's is not picklable)
        return {
            "points": self.points,
            "tensions": self.tensions,
            "fingerprint": self.fingerprint,
            "metadata": self.metadata,
        }

    def __setstate__(self, state):
        self.__init__(**state)

    @property
    def volume(self) -> float:
        """Hull volume, m^3."""
        return float(self.hull.volume)

    @property
    def bounds(self):
        """(min (3,), max (3,)) of the hull, m."""
        return self.points.min(axis=0), self.points.max(axis=0)

    def signed_distance(self, p) -> np.ndarray:
        """Signed distance to the hull planes (m): < 0 inside; exact outside near a face,
        a lower bound elsewhere. p (3,) or (N, 3)."""
        p = np.asarray(p, dtype=float)
        if p.ndim == 1:  # one point: the control loop's case
            return np.array([(self._normals @ p + self._offsets).max()])
        return (p @ self._normals.T + self._offsets).max(axis=1)

    def contains(self, p, *, margin: float = 0.0) -> np.ndarray:
        """True where p lies inside the hull grown by ``margin`` (m; < 0 shrinks it). p (3,) or (N, 3)."""
        d = self.signed_distance(p)
        out = d <= margin
        return out[0] if np.ndim(p) == 1 else out

    def sample(self, n: int, rng: np.random.Generator, *, margin: float = 0.0, batch: int | None = None):
        """n points (n, 3) uniform inside the hull grown by ``margin`` (m; < 0 to stay that far
        inside): rejection sampling in the bounding box, ``batch`` candidates per round (default 8 n)."""
        lo, hi = self.bounds
        batch = int(batch or 8 * n)
        out = np.empty((0, 3))
        while out.shape[0] < n:
            c = lo + (hi - lo) * rng.random((batch, 3))
            out = np.vstack([out, c[self.contains(c, margin=margin)]])
        return out[:n]

    # ------------------------------------------------------------------ persistence
    def save(self, path, *, all_points: bool = False) -> Path:
        """Write the workspace (.npz): the hull's vertices and their tensions, or with ``all_points``
        every sample (the cache: a loaded workspace then equals the computed one)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(
            self.metadata,
            format=FORMAT,
            fingerprint=self.fingerprint,
            volume_m3=self.volume,
            bounds_m=[b.tolist() for b in self.bounds],
        )
        v = slice(None) if all_points else self.hull.vertices
        with open(path, "wb") as fh:
            np.savez_compressed(
                fh, points=self.points[v], tensions=self.tensions[v], metadata=np.array(json.dumps(meta))
            )
        return path

    @classmethod
    def load(cls, path, robot=None) -> "ReachableWorkspace":
        """Load a saved workspace; with ``robot`` its fingerprint must match."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["metadata"]))
                ws = cls(z["points"], z["tensions"], meta["fingerprint"], meta)
        except Exception as exc:  # missing, truncated or corrupt file
            raise PCRInputError(f"cannot load workspace {path}: {exc}") from exc
        if meta.get("format") != FORMAT:
            raise PCRInputError(f"{path} is not a pcr workspace file")
        if robot is not None and ws.fingerprint != robot.fingerprint():
            raise PCRInputError(
                f"workspace {path} was computed for another robot "
                f"(fingerprint {ws.fingerprint[:12]}, robot {robot.fingerprint()[:12]})"
            )
        return ws

    @classmethod
    def load_or_compute(cls, robot, *, cache: bool = True, log=None, **options) -> "ReachableWorkspace":
        """The shipped workspace if it belongs to ``robot``, else :func:`compute_workspace` (robot,
        ``options``), through the on-disk cache (:func:`cached_workspace`) unless ``cache`` is False.
        ``log``: a logger (``info``, ``warning``) for the cache's lines (default: this module's)."""
        shipped = load_default_workspace(robot)
        if shipped is not None:
            return shipped
        if not cache:
            return compute_workspace(robot, **options)
        return cached_workspace(robot, log=log, **options)


def tension_box(robot, min_tension=None):
    """The tension box (lo (M,), hi (M,)) N; ``min_tension`` raises the lower bound (the inverse's
    pretension floor, so that the workspace is the one the inverse can reach), never above a
    tendon's upper bound."""
    lo, hi = robot.tension_bounds
    if min_tension is not None:
        lo = np.maximum(lo, np.minimum(float(min_tension), hi))
    return lo, hi


def support_tensions(robot, directions: np.ndarray, lo, hi, max_iter: int = 8) -> np.ndarray:
    """Box-vertex tensions maximising u . p(T) for each direction u (D, 3) -> (D, M)."""
    return _support(robot, directions, lo, hi, max_iter)[0]


def _support(robot, directions: np.ndarray, lo, hi, max_iter: int = 8):
    """:func:`support_tensions` and what it solved on the way: (T (D, M), positions (D, 3) m,
    converged (D,), final (D,) True where the row's equilibrium at its returned T is in positions,
    rotations (D, 3, 3) of those equilibria).

    A direction whose tensions did not change in an iteration keeps them from then on (the same T,
    the same equilibrium, the same gradient), so each iteration solves only the rows that changed in
    the one before: the same result as iterating every row."""
    D = directions.shape[0]
    T = np.tile(0.5 * (lo + hi), (D, 1))
    pos, ok, final = np.zeros((D, 3)), np.zeros(D, bool), np.zeros(D, bool)
    rot = np.tile(np.eye(3), (D, 1, 1))
    active = np.arange(D)
    for _ in range(max_iter):
        Ta = T[active]
        batch = robot.solve_batch(Ta)
        pos[active], ok[active], rot[active] = batch.positions, batch.converged, batch.rotations
        _, jac, dT = robot.residual(batch.states, Ta)
        dp = robot.state_sensitivity(jac, dT)[:, robot.layout.p]  # (A, 3, M)
        grad = np.einsum("dk,dkj->dj", directions[active], dp)
        T_new = np.where(grad > 0, hi, lo)
        changed = np.any(T_new != Ta, axis=1)
        final[active[~changed]] = True
        if not changed.any():
            break
        active = active[changed]
        T[active] = T_new[changed]
    return T, pos, ok, final, rot


#: the reachable set is a thin shell where dp/dT's smallest singular value is below this fraction of its
#: largest: its thickness (along the last left singular vector) is under that fraction of its extent
#: (a stiff rod that barely shortens: Till's steel rod is thin, the example soft robots are not)
THIN_RATIO = 1e-2


@dataclass
class TangentFrame:
    """The reachable set's local linear model at the tensions ``tensions`` (M,) N: the equilibrium
    ``position`` (3,) m and ``jacobian`` dp/dT (3, M) m/N, with its singular values (3,) m/N
    (descending) and left singular vectors ``directions`` (3, 3), columns: the set's widest to its
    thinnest direction (base frame)."""

    tensions: np.ndarray
    position: np.ndarray
    jacobian: np.ndarray
    singular_values: np.ndarray
    directions: np.ndarray

    @property
    def thinness(self) -> float:
        """Smallest / largest singular value of dp/dT: about the set's thickness over its extent."""
        s = self.singular_values
        return float(s[2] / s[0]) if s[0] > 0 else 0.0

    @property
    def thin(self) -> bool:
        """The set is a thin shell here (``thinness`` < THIN_RATIO)."""
        return self.thinness < THIN_RATIO

    def plane_axes(self) -> np.ndarray:
        """(2, 3) orthonormal axes of the shell's tangent plane (the two widest directions): the first
        the plane's direction closest to base x (base y if x is normal to it), the second the normal
        x the first, turned to have a non-negative base y component."""
        n = self.directions[:, 2]
        for axis in np.eye(3)[:2]:
            a = axis - (axis @ n) * n
            if np.linalg.norm(a) > 1e-6:
                break
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        if b[1] < 0 or (b[1] == 0 and b[0] < 0):
            b = -b
        return np.stack([a, b])

    def loop_tensions(self, offsets) -> np.ndarray:
        """Tensions (K, M) N whose linearised positions are ``position`` + the in-plane ``offsets``
        (K, 2) m along :meth:`plane_axes`: the least-norm tension change per axis (the pseudo-inverse of
        dp/dT), so a closed curve of offsets gives a closed loop of tensions."""
        steps = np.linalg.pinv(self.jacobian) @ self.plane_axes().T  # (M, 2) N per m
        return self.tensions[None, :] + np.asarray(offsets, float).reshape(-1, 2) @ steps.T


def tangent_frame(robot, tensions=None, min_tension=DEFAULT_MIN_TENSION) -> TangentFrame:
    """:class:`TangentFrame` of ``robot`` at ``tensions`` (N; default the middle of its tension box,
    the lower bound raised to ``min_tension``): one equilibrium and its implicit-function sensitivity."""
    lo, hi = tension_box(robot, min_tension)
    T = 0.5 * (lo + hi) if tensions is None else np.asarray(tensions, float).reshape(-1)
    batch = robot.solve_batch(T[None])
    if not batch.converged[0]:
        raise PCRInputError(f"the statics did not converge at tensions {np.round(T, 3).tolist()} N")
    _, jac, dT = robot.residual(batch.states, T[None])
    J = robot.state_sensitivity(jac, dT)[0, robot.layout.p]  # (3, M)
    U, s, _ = np.linalg.svd(J)
    s = np.pad(s, (0, 3 - s.size))  # fewer than three tensions: a set of no thickness
    return TangentFrame(T.copy(), batch.positions[0].copy(), J, s, U)


def compute_workspace(
    robot,
    n_directions: int = 400,
    n_random: int = 4000,
    seed: int = 0,
    min_tension=DEFAULT_MIN_TENSION,
    progress: bool = False,
) -> ReachableWorkspace:
    """Sample the reachable set and build its hull (see the module docstring).

    ``min_tension`` (N, default: the inverse's pretension) raises the lower tension bound; pass
    None for the full [T_min, T_max] box.
    """
    rng = np.random.default_rng(seed)
    lo, hi = tension_box(robot, min_tension)
    T_support, pos_support, ok_support, done, rot_support = _support(
        robot, fibonacci_sphere(n_directions), lo, hi
    )
    T_random = lo + (hi - lo) * rng.beta(0.3, 0.3, size=(n_random, robot.n_tensions))
    T = np.vstack([T_support, T_random, 0.5 * (lo + hi)[None]])
    pos, ok = np.empty((T.shape[0], 3)), np.empty(T.shape[0], bool)
    rot = np.tile(np.eye(3), (T.shape[0], 1, 1))
    solved = np.flatnonzero(done)  # support rows solved at their final tensions: not again
    pos[solved], ok[solved], rot[solved] = pos_support[solved], ok_support[solved], rot_support[solved]
    todo = np.r_[np.flatnonzero(~done), np.arange(done.size, T.shape[0])]
    chunks = np.array_split(todo, max(1, todo.size // 500))
    if progress:
        from tqdm import tqdm

        chunks = tqdm(chunks, desc="workspace", unit="chunk")
    for idx in chunks:
        b = robot.solve_batch(T[idx])
        pos[idx], ok[idx], rot[idx] = b.positions, b.converged, b.rotations
    tilt = tilt_over_workspace(robot, min_tension, samples=(T[ok], rot[ok]))
    meta = {
        "n_directions": int(n_directions),
        "n_random": int(n_random),
        "seed": int(seed),
        "non_converged": int((~ok).sum()),
        "tension_box_n": [float(lo.min()), float(hi.max())],
        "preset": robot.config.name,
        "tilt_over_workspace": tilt,
    }
    return ReachableWorkspace(pos[ok], T[ok], robot.fingerprint(), meta)


# ---------------------------------------------------------------------- cache of computed workspaces
#: environment variable naming the cache folder (default: $XDG_CACHE_HOME/pcr_ros, ~/.cache/pcr_ros)
CACHE_ENV = "PCR_CACHE_DIR"


def cache_dir() -> Path:
    """Folder of the cached workspaces: env PCR_CACHE_DIR, else $XDG_CACHE_HOME/pcr_ros/workspaces
    (XDG_CACHE_HOME defaults to ~/.cache)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser() / "workspaces"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "pcr_ros" / "workspaces"


def _code_fingerprint() -> str:
    """What a computed workspace depends on besides the robot and the options: every pcr_core source
    (the statics and this module) and the numerical libraries' versions."""
    from importlib.metadata import version

    h = hashlib.sha256(" ".join(f"{m} {version(m)}" for m in ("numba", "numpy", "scipy")).encode())
    package = Path(__file__).resolve().parent
    for path in sorted(package.rglob("*.py")):
        h.update(path.relative_to(package).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def cache_key(robot, **options) -> str:
    """Name of ``robot``'s workspace with :func:`compute_workspace` ``options`` in the cache: a hash
    of the robot's fingerprint, every option (defaults filled in) and :func:`_code_fingerprint`."""
    bound = inspect.signature(compute_workspace).bind(robot, **options)
    bound.apply_defaults()
    args = {k: v for k, v in bound.arguments.items() if k not in ("robot", "progress")}
    text = json.dumps(
        {"format": FORMAT, "robot": robot.fingerprint(), "options": args, "code": _code_fingerprint()},
        sort_keys=True,
        default=float,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def cache_path(robot, **options) -> Path:
    """The cache file of ``robot``'s workspace with ``options`` (it may not exist)."""
    name = re.sub(r"[^A-Za-z0-9_.]+", "_", str(robot.config.name or "robot"))[:40]
    return cache_dir() / f"{name}-{cache_key(robot, **options)}.npz"


def cached_workspace(robot, *, log=None, **options) -> ReachableWorkspace:
    """``robot``'s workspace with :func:`compute_workspace` ``options``, from the cache when it holds
    one, else computed and written there (atomically: a temporary file renamed). A cache file that
    does not load or belongs to another robot or other options is ignored with one warning and
    replaced; an unwritable cache folder is one warning (the computed workspace is used)."""
    import logging

    log = log or logging.getLogger(__name__)
    path = cache_path(robot, **options)
    key = path.stem.rsplit("-", 1)[1]
    if path.exists():
        try:
            ws = ReachableWorkspace.load(path, robot)
            if ws.metadata.get("cache_key") != key:
                raise PCRInputError(f"{path} was computed with other options or another pcr_core")
        except PCRInputError as exc:
            log.warning(f"ignoring the cached workspace ({exc}); computing it again")
        else:
            log.info(f"reachable workspace of robot {robot.fingerprint()[:12]} loaded from {path}")
            return ws
    t = time.perf_counter()
    ws = compute_workspace(robot, **options)
    took = time.perf_counter() - t
    ws.metadata["cache_key"] = key
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".tmp", dir=path.parent)
        os.close(fd)
        ws.save(tmp, all_points=True)
        os.replace(tmp, path)
        log.info(
            f"reachable workspace of robot {robot.fingerprint()[:12]} computed in {took:.1f} s "
            f"({len(ws.points)} samples), cached in {path}"
        )
    except OSError as exc:
        log.warning(f"cannot cache the computed workspace in {path.parent} ({exc}); using it uncached")
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return ws


def default_workspace_path() -> Path:
    return Path(__file__).resolve().parent / "models" / "workspace_default.npz"


def load_default_workspace(robot) -> ReachableWorkspace | None:
    """The shipped workspace of the default robot, or None if the robot differs / it is missing."""
    path = default_workspace_path()
    if not path.exists():
        return None
    try:
        return ReachableWorkspace.load(path, robot)
    except PCRInputError:
        return None


def plot_workspace(ws: ReachableWorkspace, path, n_slices: int = 3) -> Path:
    """3-D view of the hull and x-y slices at several heights (PNG)."""
    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()

    mm = 1e3
    P = ws.points * mm
    fig = plt.figure(figsize=(12, 4.5))
    ax = fig.add_subplot(1, n_slices + 1, 1, projection="3d")
    ax.plot_trisurf(
        P[:, 0], P[:, 1], P[:, 2], triangles=ws.hull.simplices, alpha=0.25, color="tab:blue", edgecolor="none"
    )
    ax.scatter(*P[ws.hull.vertices].T, s=2, color="k")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(f"reachable workspace\nvolume {ws.volume * 1e9:.0f} mm^3")
    lo, hi = ws.bounds
    zs = np.linspace(lo[2], hi[2], n_slices + 2)[1:-1]
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 160), np.linspace(lo[1], hi[1], 160))
    for k, z in enumerate(zs):
        a = fig.add_subplot(1, n_slices + 1, k + 2)
        pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=-1)
        inside = ws.contains(pts).reshape(gx.shape)
        a.contourf(gx * mm, gy * mm, inside.astype(float), levels=[0.5, 1.5], colors=["tab:blue"], alpha=0.5)
        a.set_aspect("equal")
        a.set_title(f"slice z = {z * mm:.2f} mm")
        a.set_xlabel("x [mm]"), a.set_ylabel("y [mm]")
    return save_figure(fig, path, dpi=110)


# ---------------------------------------------------------------------- orientation workspace
def axis_rotation(axis: str, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` rad about the base frame's ``axis`` ("x", "y" or "z")."""
    i = "xyz".index(axis)
    c, s = np.cos(angle), np.sin(angle)
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.eye(3)
    R[j, j], R[j, k], R[k, j], R[k, k] = c, -s, s, c
    return R


def _tilt_limit(
    robot, p, axis: str, sign: float, step: float, max_angle: float, tol: float, start, max_time, R0
):
    """Largest reachable |angle| (rad) of the pose (p, Rot(axis, sign angle) R0): continuation in
    ``step`` increments (each query warm-started from the last reachable one), then bisection
    to ``tol``. Returns (angle, inverse queries)."""
    lo, prev, n = 0.0, start, 0
    hi = None
    a = step
    while a <= max_angle + 1e-12:
        res = robot.inverse(p, guess=prev, orientation=axis_rotation(axis, sign * a) @ R0, max_time=max_time)
        n += 1
        if not res.reachable:
            hi = a
            break
        lo, prev = a, res
        a += step
    if hi is None:
        return lo, n
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        R = axis_rotation(axis, sign * mid) @ R0
        res = robot.inverse(p, guess=prev, orientation=R, max_time=max_time)
        n += 1
        if res.reachable:
            lo, prev = mid, res
        else:
            hi = mid
    return lo, n


def tilt_range(
    robot,
    positions,
    axes=("x", "y"),
    step_deg: float = 0.25,
    max_deg: float = 10.0,
    tol_deg: float = 0.01,
    max_time: float | None = 2.0,
) -> list:
    """Reachable tilt range of the platform about the base x and y axes at given positions (a pose
    target: at least six tensions).

    For each position p (m, base frame) and axis, the poses (p, Rot(axis, angle) R0) are tried with
    the physics inverse (``robot.inverse(p, orientation=...)``, tensions within the bounds and
    above the pretension). The reference orientation R0 is level (identity) where the level pose is
    reachable, else the orientation the position-only inverse (least effort) gives there (a robot
    whose orientation follows its position, such as clamped legs, is never level off-centre).
    Starting from R0 (angle 0), the angle grows in ``step_deg`` steps in each direction until the
    inverse reports the pose unreachable, then the boundary is bisected to ``tol_deg``. Each query
    has the time budget ``max_time`` s (a timed-out query counts as unreachable). Returns one dict
    per position and axis: ``position_m``, ``axis``, ``level_reachable``, ``reference`` ("level",
    "least_effort", or "unreachable" where even the position is not), and where the reference is
    reachable ``reference_tilt_deg`` (:func:`normal_tilt` of R0, about x and y), ``min_deg`` /
    ``max_deg`` (the reachable interval of angles containing 0, to ``tol_deg``) and ``queries``.
    """
    out = []
    step, top, tol = np.radians(step_deg), np.radians(max_deg), np.radians(tol_deg)
    for p in np.atleast_2d(np.asarray(positions, dtype=float)):
        level = robot.inverse(p, orientation=np.eye(3), max_time=max_time)
        start, reference, n0 = level, "level", 1
        if not level.reachable:
            start, reference, n0 = robot.inverse(p, max_time=max_time), "least_effort", 2
            if not start.reachable:
                reference = "unreachable"
        R0 = start.rotation if reference == "least_effort" else np.eye(3)
        for axis in axes:
            row = {
                "position_m": p.tolist(),
                "axis": axis,
                "level_reachable": bool(level.reachable),
                "reference": reference,
            }
            if reference != "unreachable":
                a_pos, n1 = _tilt_limit(robot, p, axis, 1.0, step, top, tol, start, max_time, R0)
                a_neg, n2 = _tilt_limit(robot, p, axis, -1.0, step, top, tol, start, max_time, R0)
                row.update(
                    reference_tilt_deg=np.degrees(normal_tilt(R0)).tolist(),
                    min_deg=-float(np.degrees(a_neg)),
                    max_deg=float(np.degrees(a_pos)),
                    queries=n0 + n1 + n2,
                )
            out.append(row)
    return out


def normal_tilt(rotations) -> np.ndarray:
    """Tilt (..., 2) rad of the platform normal n (body z, the rotations' (..., 3, 3) third column)
    about base x and base y: atan2(-n_y, n_z) and atan2(n_x, n_z), the angles Rot(x, .) and
    Rot(y, .) that turn base z into n's projection on the y-z and the x-z plane."""
    n = np.asarray(rotations, float)[..., :, 2]
    return np.stack([np.arctan2(-n[..., 1], n[..., 2]), np.arctan2(n[..., 0], n[..., 2])], axis=-1)


def _normal_tilt_gradient(rotations, d_rot) -> np.ndarray:
    """d(normal_tilt)/dT (N, 2, M) rad/N from the rotations (N, 3, 3) and their world-frame rotation
    increments per tension d_rot (N, 3, M) (dn = omega x n)."""
    n = rotations[:, :, 2]
    dn = np.cross(d_rot, n[:, :, None], axisa=1, axisb=1, axisc=1)  # (N, 3, M)
    nx, ny, nz = (n[:, k, None] for k in range(3))
    gx = (ny * dn[:, 2] - nz * dn[:, 1]) / (ny**2 + nz**2)
    gy = (nz * dn[:, 0] - nx * dn[:, 2]) / (nx**2 + nz**2)
    return np.stack([gx, gy], axis=1)


def _tilt_ascent(robot, axis: int, sign: float, T0, lo, hi, value0: float, max_iter: int = 30):
    """Maximise sign * normal_tilt(T)[axis] over the box [lo, hi] from T0 (value value0): L-BFGS-B
    with the implicit-function gradient. Returns (value, tensions, every statics converged)."""
    # here, not at module level: only computing a workspace needs it (the nodes compute theirs at
    # start-up, or load it from the cache; a node's start-up should not pay for the import otherwise)
    from scipy.optimize import minimize

    ok = [True]

    def f(T):
        batch = robot.solve_batch(T[None])
        if not batch.converged[0]:
            ok[0] = False
            return np.inf, np.zeros_like(T)
        _, jac, dT = robot.residual(batch.states, T[None])
        d_rot = robot.state_sensitivity(jac, dT)[:, robot.layout.r]
        value = sign * normal_tilt(batch.rotations)[0, axis]
        grad = sign * _normal_tilt_gradient(batch.rotations, d_rot)[0, axis]
        return -value, -grad

    res = minimize(
        f, T0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)), options={"maxiter": max_iter}
    )
    if np.isfinite(res.fun) and -res.fun > value0:
        return float(-res.fun), np.clip(res.x, lo, hi), ok[0]
    return float(value0), np.asarray(T0, float), ok[0]


def tilt_over_workspace(robot, min_tension=DEFAULT_MIN_TENSION, max_iter: int = 8, samples=None) -> dict:
    """How far the platform (a single robot: its tip) tilts as it moves over the tension box: the
    extremes of :func:`normal_tilt` about base x and base y, each from box-vertex support iterations
    like the workspace's positions (T_j = T_max where the tilt's sensitivity to T_j has the sign of
    the extreme sought, else T_min, until it stops changing; the best equilibrium seen is kept,
    then a bounded ascent from it, L-BFGS-B: an extreme need not be a vertex), started from the
    middle of the box and, with ``samples`` (tensions (K, M) N, rotations (K, 3, 3)
    of converged equilibria: the workspace's), from the sample at each extreme; the extremes are over
    the samples and the iterations. Any number of tensions: this is the tilt that comes with the
    positions (a lower bound on the true extremes), not a pose target.

    Returns ``about_x_deg`` and ``about_y_deg`` ([min, max] deg), ``rest_deg`` (the tilt about x and
    y at the lower tension bounds), ``extreme_tensions_n`` (the tensions of [x min, x max, y min,
    y max], N) and ``converged`` (every extreme's statics converged)."""
    lo, hi = tension_box(robot, min_tension)
    signs = np.tile([-1.0, 1.0], 2)  # objectives: x min, x max, y min, y max
    axis = np.repeat([0, 1], 2)
    T = np.tile(0.5 * (lo + hi), (4, 1))
    best = np.full(4, -np.inf)
    best_T, ok = T.copy(), np.ones(4, bool)
    if samples is not None and len(samples[0]):
        values = signs * normal_tilt(samples[1])[:, axis]  # (K, 4)
        k = values.argmax(axis=0)
        best, best_T = values[k, np.arange(4)], np.asarray(samples[0], float)[k].copy()
        T = np.vstack([T, best_T])
        signs, axis = np.tile(signs, 2), np.tile(axis, 2)
    rows = np.arange(T.shape[0])
    goal = rows % 4  # the objective each row seeks
    for _ in range(max_iter):
        batch = robot.solve_batch(T[rows])
        value = signs[rows] * normal_tilt(batch.rotations)[np.arange(rows.size), axis[rows]]
        for i in np.flatnonzero(batch.converged):
            g = goal[rows[i]]
            if value[i] > best[g]:
                best[g], best_T[g] = value[i], T[rows[i]]
        ok[goal[rows[~batch.converged]]] = False
        _, jac, dT = robot.residual(batch.states, T[rows])
        d_rot = robot.state_sensitivity(jac, dT)[:, robot.layout.r]
        grad = _normal_tilt_gradient(batch.rotations, d_rot)[np.arange(rows.size), axis[rows]]
        T_new = np.where(signs[rows, None] * grad > 0, hi, lo)
        changed = np.any(T_new != T[rows], axis=1)
        if not changed.any():
            break
        rows = rows[changed]
        T[rows] = T_new[changed]
    for g in range(4):  # the extremes need not be box vertices: a bounded ascent from the best one
        best[g], best_T[g], fine = _tilt_ascent(robot, axis[g], signs[g], best_T[g], lo, hi, best[g])
        ok[g] &= fine
    rest = normal_tilt(robot.solve(lo).rotation)
    ext = np.degrees(signs[:4] * best)
    return {
        "about_x_deg": [float(ext[0]), float(ext[1])],
        "about_y_deg": [float(ext[2]), float(ext[3])],
        "rest_deg": np.degrees(rest).tolist(),
        "extreme_tensions_n": best_T.tolist(),
        "converged": bool(ok.all() and np.isfinite(best).all()),
    }


def default_tilt_positions(robot, ws=None) -> np.ndarray:
    """Positions for :func:`tilt_range` (m): the platform at rest (all tensions at the pretension),
    above it at the middle height of the workspace, and off-centre there along x by a quarter of the
    workspace's x half-extent (x, y of the rest pose to the nanometre: 0 for a symmetric robot)."""
    lo_t, _ = tension_box(robot, DEFAULT_MIN_TENSION)
    rest = robot.solve(lo_t).position
    x0, y0 = (float(v) + 0.0 for v in np.round(rest[:2], 9))
    pts = [np.array([x0, y0, rest[2]])]
    if ws is not None:
        lo, hi = ws.bounds
        mid = 0.5 * (lo[2] + hi[2])
        pts += [np.array([x0, y0, mid]), np.array([x0 + 0.125 * (hi[0] - lo[0]), y0, mid])]
    return np.array(pts)


def plot_tilt_range(rows: list, path) -> Path:
    """Reachable tilt intervals about x and y per position (PNG)."""
    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()

    labels = sorted({tuple(r["position_m"]) for r in rows}, key=lambda p: (p[2], p[0], p[1]))
    fig, ax = plt.subplots(figsize=(7, 1.0 + 0.8 * len(labels)))
    for k, pos in enumerate(labels):
        for r in rows:
            if tuple(r["position_m"]) != pos or "min_deg" not in r:
                continue
            off = -0.15 if r["axis"] == "x" else 0.15
            ax.plot(
                [r["min_deg"], r["max_deg"]],
                [k + off, k + off],
                lw=6,
                solid_capstyle="butt",
                marker="|",
                markersize=14,
                color="tab:blue" if r["axis"] == "x" else "tab:orange",
                label=f"about {r['axis']}" if k == 0 else None,
            )
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels([f"({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}, {p[2] * 1e3:.1f}) mm" for p in labels])
    ax.axvline(0.0, color="k", lw=0.5)
    ax.set_xlabel("reachable platform tilt [deg]")
    ax.set_title("reachable tilt range (physics inverse, tension bounds)")
    ax.legend(loc="best")
    return save_figure(fig, path, dpi=110)
