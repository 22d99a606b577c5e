"""Periodic setpoint paths (pure numpy): phase s in [0, 1) per cycle -> platform targets (m, base frame).

All shapes are closed (the end of a cycle is its start), so cycles chain without jumps:
circle (radius ``size`` in the horizontal plane through ``centre``), figure8 (Gerono lemniscate,
half-width ``size``), helix (``turns`` circles of radius ``size`` per cycle while z goes up ``height``
and back down), line (back and forth, amplitude ``size`` along ``direction``), waypoints (closed
polyline through the points of a CSV/YAML file, constant speed; ``centre``/``size`` unused).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

SHAPES = ("circle", "figure8", "helix", "line", "waypoints")


def path(shape: str, s, centre, size: float, *, turns: int = 2, height: float = 0.01,
         direction=(1.0, 0.0, 0.0), waypoints: np.ndarray | None = None) -> np.ndarray:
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


def _polyline(pts: np.ndarray, u: np.ndarray) -> np.ndarray:
    closed = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] == 0:
        return np.repeat(pts[:1], u.size, axis=0)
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
        raise ValueError(f"{p}: need at least two waypoints of three numbers (x, y, z in m), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{p}: waypoints contain NaN/inf")
    return arr
