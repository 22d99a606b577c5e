"""Calibration recordings: settled samples of commanded tensions and measured platform poses.

One recording is a dict (the interface of :func:`pcr_core.recordings.read_bag`)::

    stamp (n,) s | tensions (n, M) N commanded | position (n, 3) m measured (base frame)
    quaternion (n, 4) xyzw measured platform orientation, or None | dropped {reason: count}

Files: a rosbag2 MCAP bag (a folder or ``.mcap``, read by :func:`pcr_core.recordings.read_bag`),
CSV (header ``stamp,t0..t{M-1},x,y,z[,qx,qy,qz,qw]``, one settled sample per row, ``#`` comments)
or NPZ (arrays named as the dict's keys; ``quaternion`` optional). Every check fails with one
:class:`~pcr_core.errors.PCRInputError` line naming the file.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pcr_core.errors import PCRInputError

POSITION_COLUMNS = ("x", "y", "z")
QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")


def tension_columns(n_tensions: int) -> list[str]:
    """The CSV's tension column names t0 .. t{M-1} (tension order of the robot file)."""
    return [f"t{k}" for k in range(n_tensions)]


def csv_header(n_tensions: int, orientation: bool) -> list[str]:
    cols = ["stamp", *tension_columns(n_tensions), *POSITION_COLUMNS]
    return cols + list(QUATERNION_COLUMNS) if orientation else cols


def load_recording(path, n_tensions: int) -> dict:
    """The settled samples of one recording file (see the module docstring), checked."""
    p = Path(path)
    if p.is_dir() or p.suffix.lower() == ".mcap":
        if not p.exists():
            raise PCRInputError(f"recording {p}: no such file or folder")
        try:
            from pcr_core.recordings import read_bag  # the bag reader (rosbag2 MCAP)
        except ImportError as exc:
            raise PCRInputError(f"recording {p}: cannot read rosbag2 bags here ({exc})") from None
        rec = read_bag(str(p), n_tensions)
    elif not p.exists():
        raise PCRInputError(f"recording {p}: no such file or folder")
    elif p.suffix.lower() == ".csv":
        rec = read_csv(p, n_tensions)
    elif p.suffix.lower() == ".npz":
        rec = read_npz_recording(p, n_tensions)
    else:
        raise PCRInputError(
            f"recording {p}: unknown format (a rosbag2 folder or .mcap bag, a .csv or a .npz file)"
        )
    return check_recording(rec, n_tensions, str(p))


def read_csv(path, n_tensions: int) -> dict:
    """A CSV recording (header ``stamp,t0..,x,y,z[,qx,qy,qz,qw]``; ``#`` lines are comments)."""
    p = Path(path)
    try:
        lines = [ln for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip() and ln[0] != "#"]
    except (OSError, UnicodeDecodeError) as exc:
        raise PCRInputError(f"recording {p}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if not lines:
        raise PCRInputError(f"recording {p}: no header and no samples")
    rows = list(csv.reader(lines))
    header = [c.strip() for c in rows[0]]
    need = ["stamp", *tension_columns(n_tensions), *POSITION_COLUMNS]
    missing = [c for c in need if c not in header]
    if missing:
        raise PCRInputError(
            f"recording {p}: missing columns {missing} (header stamp,t0..t{n_tensions - 1},x,y,z"
            "[,qx,qy,qz,qw] for this robot's tensions)"
        )
    extra_t = [c for c in header if c.startswith("t") and c[1:].isdigit() and int(c[1:]) >= n_tensions]
    if extra_t:
        raise PCRInputError(
            f"recording {p}: {n_tensions + len(extra_t)} tension columns, the robot has {n_tensions}"
        )
    has_q = [c in header for c in QUATERNION_COLUMNS]
    if any(has_q) and not all(has_q):
        raise PCRInputError(f"recording {p}: quaternion columns must be all of qx,qy,qz,qw or none")
    data = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise PCRInputError(f"recording {p}: row {i} has {len(row)} values, the header {len(header)}")
        try:
            data.append([float(v) for v in row])
        except ValueError:
            raise PCRInputError(f"recording {p}: row {i} is not all numbers") from None
    a = np.array(data, dtype=float).reshape(len(data), len(header))
    col = {c: a[:, j] for j, c in enumerate(header)}
    return {
        "stamp": col["stamp"],
        "tensions": np.stack([col[c] for c in tension_columns(n_tensions)], axis=1),
        "position": np.stack([col[c] for c in POSITION_COLUMNS], axis=1),
        "quaternion": np.stack([col[c] for c in QUATERNION_COLUMNS], axis=1) if all(has_q) else None,
        "dropped": {},
    }


def read_npz_recording(path, n_tensions: int) -> dict:
    """An NPZ recording: arrays ``stamp``, ``tensions``, ``position`` [, ``quaternion``]."""
    from pcr_core.io import read_npz

    data = read_npz(path)
    missing = [k for k in ("stamp", "tensions", "position") if k not in data]
    if missing:
        raise PCRInputError(f"recording {path}: missing arrays {missing}")
    dropped = {}
    if "dropped_reasons" in data and "dropped_counts" in data:
        dropped = {str(r): int(c) for r, c in zip(data["dropped_reasons"], data["dropped_counts"])}
    return {
        "stamp": data["stamp"],
        "tensions": data["tensions"],
        "position": data["position"],
        "quaternion": data.get("quaternion"),
        "dropped": dropped,
    }


def check_recording(rec: dict, n_tensions: int, where: str) -> dict:
    """The recording with float arrays, sorted by stamp, after the shape / NaN / stamp checks."""
    try:
        stamp = np.asarray(rec["stamp"], dtype=float).reshape(-1)
        T = np.asarray(rec["tensions"], dtype=float)
        P = np.asarray(rec["position"], dtype=float)
        Q = rec.get("quaternion")
        Q = None if Q is None else np.asarray(Q, dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise PCRInputError(f"recording {where}: not a recording of numbers ({exc})") from None
    n = stamp.size
    if n == 0:
        raise PCRInputError(f"recording {where}: no settled samples")
    if T.ndim != 2 or T.shape[1] != n_tensions:
        raise PCRInputError(
            f"recording {where}: tensions have shape {T.shape}, the robot has {n_tensions} tensions"
        )
    for name, a, w in (("tensions", T, n_tensions), ("position", P, 3), ("quaternion", Q, 4)):
        if a is None:
            continue
        if a.shape != (n, w):
            raise PCRInputError(
                f"recording {where}: {name} has shape {a.shape}, expected ({n}, {w}) for {n} stamps "
                "(mismatched lengths)"
            )
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            raise PCRInputError(
                f"recording {where}: {int(bad.sum())} samples with NaN/inf {name} "
                f"(first at row {int(np.argmax(bad))})"
            )
    if not np.all(np.isfinite(stamp)):
        raise PCRInputError(f"recording {where}: NaN/inf stamps")
    if Q is not None:
        norm = np.linalg.norm(Q, axis=1)
        if np.any(np.abs(norm - 1.0) > 1e-3):
            raise PCRInputError(f"recording {where}: quaternions must have unit norm (xyzw)")
        Q = Q / norm[:, None]
    order = np.argsort(stamp, kind="stable")
    if np.any(np.diff(stamp[order]) == 0):
        raise PCRInputError(f"recording {where}: repeated stamps (each sample needs its own stamp)")
    dropped = {str(k): int(v) for k, v in dict(rec.get("dropped") or {}).items()}
    return {
        "stamp": stamp[order],
        "tensions": T[order],
        "position": P[order],
        "quaternion": None if Q is None else Q[order],
        "dropped": dropped,
    }


def write_recording(path, rec: dict) -> Path:
    """Write a recording as CSV or NPZ (by the suffix), atomically; the columns of the module
    docstring."""
    from pcr_core.cli.common import write_atomically

    p = Path(path)
    T = np.asarray(rec["tensions"], dtype=float)
    Q = rec.get("quaternion")
    if p.suffix.lower() == ".npz":
        from pcr_core.io import write_npz

        arrays = {k: np.asarray(rec[k], dtype=float) for k in ("stamp", "tensions", "position")}
        if Q is not None:
            arrays["quaternion"] = np.asarray(Q, dtype=float)
        d = rec.get("dropped") or {}
        if d:
            arrays["dropped_reasons"] = np.array(list(d), dtype=str)
            arrays["dropped_counts"] = np.array(list(d.values()), dtype=np.int64)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_npz(p, arrays)
        return p
    if p.suffix.lower() != ".csv":
        raise PCRInputError(f"recording {p}: write .csv or .npz")
    cols = [np.asarray(rec["stamp"], float)[:, None], T, np.asarray(rec["position"], float)]
    if Q is not None:
        cols.append(np.asarray(Q, float))
    a = np.hstack(cols)
    header = ",".join(csv_header(T.shape[1], Q is not None))
    body = "\n".join(",".join(repr(float(v)) for v in row) for row in a)
    return write_atomically(p, lambda tmp: tmp.write_text(header + "\n" + body + "\n"))


def merge_dropped(recs) -> dict:
    """The dropped-sample counts of several recordings, summed by reason."""
    out: dict = {}
    for r in recs:
        for k, v in r["dropped"].items():
            out[k] = out.get(k, 0) + int(v)
    return out
