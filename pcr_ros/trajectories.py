"""Periodic setpoint paths (pure numpy): phase s in [0, 1) per cycle -> platform targets (m, base frame).

All shapes are closed (the end of a cycle is its start), so cycles chain without jumps:
circle (radius ``size`` in the horizontal plane through ``centre``), figure8 (Gerono lemniscate,
half-width ``size``), helix (``turns`` circles of radius ``size`` per cycle while z goes up ``height``
and back down), line (back and forth, amplitude ``size`` along ``direction``), waypoints (closed
polyline through the points of a CSV/YAML file, constant speed, a repeated row a dwell; ``centre``/``size``
unused). :class:`SampledPath`: a closed path through sampled points (trajectory_node's path on a thin
reachable shell, the forward equilibria of a loop of tensions).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# at module level: a node's first pose target pays no lazy scipy import
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

SHAPES = ("circle", "figure8", "helix", "line", "waypoints")


def path(
    shape: str,
    s,
    centre,
    size: float,
    *,
    turns: int = 2,
    height: float = 0.01,
    direction=(1.0, 0.0, 0.0),
    waypoints: np.ndarray | None = None,
) -> np.ndarray:
    """Targets (N, 3) (or (3,) for scalar ``s``) at phases ``s`` (cycles; only the fraction matters)."""
    s_arr = np.asarray(s, float)
    u = np.mod(np.atleast_1d(s_arr), 1.0)
    if shape == "waypoints":
        if waypoints is None:
            raise ValueError("shape 'waypoints' needs a waypoints file")
        return _polyline(np.asarray(waypoints, float), u).reshape(np.shape(s_arr) + (3,))
    c = np.asarray(centre, float).reshape(3)
    w = 2.0 * np.pi * u
    zeros = np.zeros_like(u)
    if shape == "circle":
        off = size * np.stack([np.cos(w), np.sin(w), zeros], axis=1)
    elif shape == "figure8":
        off = size * np.stack([np.sin(w), np.sin(w) * np.cos(w), zeros], axis=1)
    elif shape == "helix":
        wt = turns * w
        z = height * (1.0 - np.abs(2.0 * u - 1.0)) - 0.5 * height  # up then down, mean zero
        off = np.stack([size * np.cos(wt), size * np.sin(wt), z], axis=1)
    elif shape == "line":
        d = np.asarray(direction, float).reshape(3)
        n = np.linalg.norm(d)
        if not np.isfinite(n) or n == 0:
            raise ValueError("line direction must be a non-zero finite vector")
        off = (size * np.sin(w))[:, None] * (d / n)[None, :]
    else:
        raise ValueError(f"unknown shape {shape!r}; one of {', '.join(SHAPES)}")
    return (c[None, :] + off).reshape(np.shape(s_arr) + (3,))


class SampledPath:
    """A closed path through ``points`` (K, 3) m at the phases k / K of a cycle (k = 0 .. K - 1): a
    periodic cubic spline between them (K >= 4). Called with phases ``s`` (cycles; only the fraction
    matters) it returns (N, 3), or (3,) for scalar ``s``."""

    def __init__(self, points):
        pts = np.asarray(points, float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 4 or not np.all(np.isfinite(pts)):
            raise ValueError(f"a sampled path needs at least 4 finite points (K, 3), got shape {pts.shape}")
        k = pts.shape[0]
        self.points = pts
        self._spline = CubicSpline(np.arange(k + 1) / k, np.vstack([pts, pts[:1]]), bc_type="periodic")

    def __call__(self, s) -> np.ndarray:
        return self._spline(np.mod(np.asarray(s, float), 1.0))


def _polyline(pts: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Constant speed along the moving segments; a row repeated (a zero-length segment) holds its point
    for 1 / rows of the cycle (a dwell: with ``period`` = rows / rate, one setpoint per repeat)."""
    closed = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    if seg.sum() == 0:
        return np.repeat(pts[:1], u.size, axis=0)
    held = seg == 0
    share = np.where(held, 1.0 / seg.size, seg / seg.sum() * (1.0 - held.sum() / seg.size))
    cum = np.concatenate([[0.0], np.cumsum(share)])
    return np.stack([np.interp(u * cum[-1], cum, closed[:, k]) for k in range(3)], axis=1)


def load_waypoints(file) -> np.ndarray:
    """(N, 3) waypoints (m, base frame) from CSV (x,y,z rows; an optional header row) or YAML
    (a list of [x, y, z] or a mapping with key ``waypoints``). ValueError on anything else."""
    p = Path(file)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read waypoints file {p}: {exc}") from None
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"{p}: invalid YAML ({exc})") from None
        if isinstance(data, dict):
            data = data.get("waypoints")
    else:
        rows = [r.strip() for r in text.splitlines() if r.strip() and not r.lstrip().startswith("#")]
        data = []
        for i, r in enumerate(rows):
            cells = [c.strip() for c in r.replace(";", ",").split(",")]
            try:
                data.append([float(c) for c in cells])
            except ValueError:
                if i == 0:  # header
                    continue
                raise ValueError(f"{p}: row {i + 1} is not three numbers: {r!r}") from None
    try:
        arr = np.asarray(data, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{p}: waypoints must be rows of three numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
        raise ValueError(
            f"{p}: need at least two waypoints of three numbers (x, y, z in m), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{p}: waypoints contain NaN/inf")
    return arr


# ------------------------------------------------------------------------------------- pose paths
#: pose paths: every position shape (with a constant tilt) and tilt_circle (position fixed at ``centre``,
#: the platform normal on a cone of half-angle ``tilt`` about the base z axis)
POSE_SHAPES = SHAPES + ("tilt_circle",)


def tilt_rotation(tilt, azimuth) -> np.ndarray:
    """Rotations (..., 3, 3) that tilt the platform normal (body z) from the base z axis by ``tilt``
    (rad) towards the horizontal direction at ``azimuth`` (rad from base x), with no twist: the rotation
    about the horizontal axis (-sin azimuth, cos azimuth, 0). Its normal is
    (sin tilt cos azimuth, sin tilt sin azimuth, cos tilt)."""
    tilt, azimuth = np.broadcast_arrays(np.asarray(tilt, float), np.asarray(azimuth, float))
    rotvec = tilt[..., None] * np.stack([-np.sin(azimuth), np.cos(azimuth), np.zeros_like(azimuth)], -1)
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(tilt.shape + (3, 3))


def pose_path(
    shape: str, s, centre, size: float, *, tilt: float = 0.0, tilt_azimuth: float = 0.0, **kwargs
) -> tuple[np.ndarray, np.ndarray]:
    """Pose targets at phases ``s`` (cycles): positions (N, 3) m and rotations (N, 3, 3) (or (3,) and
    (3, 3) for scalar ``s``), base frame.

    ``tilt_circle``: position ``centre``; the platform normal goes once round the cone of half-angle
    ``tilt`` (rad) about base z per cycle, starting at azimuth ``tilt_azimuth`` (no twist about the
    normal). Any other shape: the position path of :func:`path` (``size``, ``kwargs``) with the
    constant orientation ``tilt_rotation(tilt, tilt_azimuth)``.
    """
    tilt = float(tilt)
    if not np.isfinite(tilt) or not 0.0 <= tilt < 0.5 * np.pi:
        raise ValueError(f"tilt must be in [0, pi/2) rad, got {tilt}")
    s_arr = np.asarray(s, float)
    if shape == "tilt_circle":
        positions = np.broadcast_to(np.asarray(centre, float).reshape(3), s_arr.shape + (3,)).copy()
        azimuth = tilt_azimuth + 2.0 * np.pi * np.mod(s_arr, 1.0)
    else:
        positions = path(shape, s_arr, centre, size, **kwargs)
        azimuth = np.full(s_arr.shape, float(tilt_azimuth))
    return positions, tilt_rotation(np.full(s_arr.shape, tilt), azimuth)


def orientation_error(R_target, R) -> np.ndarray:
    """Angle (rad, in [0, pi]) of ``R_target^T R`` for rotations (..., 3, 3): how far the achieved
    orientation is from the target (scipy's rotation magnitude, accurate at small angles too)."""
    M = np.swapaxes(np.asarray(R_target, float), -1, -2) @ np.asarray(R, float)
    return Rotation.from_matrix(M.reshape(-1, 3, 3)).magnitude().reshape(M.shape[:-2])


def quaternion_rotation(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (x, y, z, w), normalised; ValueError if it is not finite
    or its norm is (numerically) zero."""
    q = np.asarray(q, float).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"quaternion must be 4 finite numbers (x, y, z, w), got {q.tolist()}")
    if float(np.linalg.norm(q)) < 1e-9:
        raise ValueError(f"quaternion has zero norm: {q.tolist()}")
    return Rotation.from_quat(q).as_matrix()
