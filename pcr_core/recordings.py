"""Calibration recordings: each commanded tension vector paired with the platform pose it produced.

:func:`read_bag` reads the rosbag2 (MCAP) bag that trajectory_node writes with ``bag_path``
(pcr_ros.recording): the commands are inverse_node's ``tension_state`` (sensor_msgs/JointState,
effort = tensions N in tension order, header stamp = the stamp of the target they answer), the
measurements ``platform_position`` (geometry_msgs/PointStamped, m, base frame) and ``platform_pose``
(geometry_msgs/PoseStamped: position m and orientation x, y, z, w). Pure Python (rosbags), no ROS.

Pairing (``pairing``): ``stamp`` pairs a measurement with the command whose header stamp it carries
(simulator_node, or a robot driver that copies the command's stamp); ``time`` with the latest command
recorded before it (a motion-capture system that stamps its capture time); ``auto`` takes ``stamp``
when most measurement stamps are command stamps, ``time`` when none is and the measurements' stamps
lie within the commands' time span (the same clock), and refuses anything else.

Only settled samples are kept: a run of commands whose tensions stay within ``tolerance`` N of the
run's first one is a dwell; a measurement of that run counts once ``settle_time`` s (recording
time) have passed since the dwell began (its first command recorded and its first measurement: a
plant that received the command late settles late), and of those
``keep`` = ``last`` keeps the last of each dwell (the most settled; one row per dwell), ``mean`` their
average (noise / sqrt(k)), ``all`` every one. Everything left out is counted by reason in
``dropped``. A recording that cannot give samples is one :class:`RecordingError` line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pcr_core.errors import PCRInputError

COMMAND_TOPIC = "tension_state"
POSITION_TOPIC = "platform_position"
POSE_TOPIC = "platform_pose"
#: default settle time, s: a dwell's command must have stood this long (the shipped mismatched
#: plant lags 30 ms; a physics solve of a jump and the slew ramp come before the dwell starts)
SETTLE_TIME_S = 0.25
#: default largest change of any tension within one dwell, N
TOLERANCE_N = 1e-4
KEEP = ("last", "mean", "all")
PAIRING = ("auto", "stamp", "time")
#: reasons in ``dropped``
DROP_REASONS = {
    "unpaired": "the measurement's stamp is no command's stamp",
    "before_first_command": "measured before any command was recorded",
    "not_settled": "the command had changed less than settle_time before",
    "dwell_repeats": "settled, but not the one kept for its dwell (keep='last' / 'mean')",
}


class RecordingError(PCRInputError):
    """A recording that cannot give calibration samples (one line: what is wrong, where, what to do)."""


# ------------------------------------------------------------------------------------------ reading
def bag_source(path) -> Path:
    """What rosbags reads for ``path``: a rosbag2 folder (``metadata.yaml``) or an ``.mcap`` file (also
    the one .mcap of a folder without ``metadata.yaml``: a recorder that was killed before closing)."""
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return p
        mcaps = sorted(p.glob("*.mcap"))
        if len(mcaps) == 1:
            return mcaps[0]
        if not any(p.iterdir()):
            raise RecordingError(f"{p}: an empty folder, not a recording (a rosbag2 folder or .mcap file)")
        raise RecordingError(
            f"{p}: not a rosbag2 folder (no metadata.yaml, {len(mcaps)} .mcap files; give the .mcap file)"
        )
    if p.is_file() and p.suffix == ".mcap":
        return p
    if not p.exists():
        raise RecordingError(f"{p}: no such bag folder or .mcap file")
    raise RecordingError(f"{p}: not a recording (a rosbag2 folder or its .mcap file)")


def _topic_name(topics, name: str, src) -> str | None:
    """The recorded topic ``name`` in any namespace (``/name``, ``/ns/name``); None if absent."""
    found = sorted(t for t in topics if t == f"/{name}" or t.endswith(f"/{name}"))
    if len(found) > 1:
        raise RecordingError(
            f"{src}: {len(found)} topics named {name} ({', '.join(found)}); record one robot"
        )
    return found[0] if found else None


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _read_topics(src: Path) -> tuple[dict, list[str]]:
    """{name: [(log time ns, message), ...]} of the three calibration topics, and every topic seen."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    try:
        # a rosbag2 folder through the rosbag2 reader (AnyReader takes a folder named *.bag for ROS 1)
        opened = Reader(src) if src.is_dir() else AnyReader([src], default_typestore=store)
        with opened as reader:
            deserialize = store.deserialize_cdr if src.is_dir() else reader.deserialize
            topics = sorted({c.topic for c in reader.connections})
            wanted = {}
            for name in (COMMAND_TOPIC, POSITION_TOPIC, POSE_TOPIC):
                topic = _topic_name(topics, name, src)
                if topic is not None:
                    wanted[topic] = name
                    out[name] = []
            conns = [c for c in reader.connections if c.topic in wanted]
            if conns:
                for conn, t, raw in reader.messages(connections=conns):
                    out[wanted[conn.topic]].append((t, deserialize(raw, conn.msgtype)))
    except RecordingError:
        raise
    except OSError as exc:
        raise RecordingError(f"{src}: cannot read the recording ({exc.strerror or exc})") from None
    except Exception as exc:  # rosbags' reader errors: a damaged, truncated or foreign file
        reason = str(exc).rstrip(".") or type(exc).__name__
        raise RecordingError(
            f"{src}: cannot read the recording ({reason}); a truncated or damaged .mcap (a recorder "
            "that was not closed?)"
        ) from None
    return out, topics


def _finite(name: str, values: np.ndarray, log_ns: np.ndarray, src) -> None:
    bad = ~np.all(np.isfinite(values), axis=1)
    if bad.any():
        t = 1e-9 * (log_ns[bad][0] - log_ns[0])
        raise RecordingError(
            f"{src}: {int(bad.sum())} of {len(bad)} {name} messages hold NaN/inf (the first {t:.3f} s "
            "into the recording); fix the source or cut the recording"
        )


def _runs(effort: np.ndarray, tolerance: float) -> np.ndarray:
    """Dwell index per command (in recording order): a new dwell whenever any tension differs from the
    current dwell's first command by more than ``tolerance`` N."""
    run = np.zeros(len(effort), dtype=np.int64)
    k, ref = 0, effort[0]
    for i in range(1, len(effort)):
        if np.max(np.abs(effort[i] - ref)) > tolerance:
            k, ref = k + 1, effort[i]
        run[i] = k
    return run


def read_bag(
    path: str,
    n_tensions: int,
    *,
    settle_time: float = SETTLE_TIME_S,
    tolerance: float = TOLERANCE_N,
    keep: str = "last",
    pairing: str = "auto",
) -> dict:
    """Settled, stamp-paired calibration samples of a rosbag2 recording (see the module docstring).

    Returns ``{"stamp": (n,) s (the measurement's header stamp), "tensions": (n, n_tensions) N
    commanded, "position": (n, 3) m measured (``platform_position``, else ``platform_pose``'s
    position), "quaternion": (n, 4) x, y, z, w (``platform_pose`` with the same stamp; a dwell's
    measurements whose pose the recorder lost are skipped) or None (no poses, or a kept dwell without
    one), "dropped": {reason: count}}`` in time order. :class:`RecordingError` (a ValueError) for a missing or
    unreadable bag, a bag without the commands or the measurements, commands of another length,
    NaN/inf samples, measurement stamps that match neither the commands' stamps nor their clock, or
    no settled sample.
    """
    if keep not in KEEP:
        raise RecordingError(f"keep must be one of {', '.join(KEEP)}, got {keep!r}")
    if pairing not in PAIRING:
        raise RecordingError(f"pairing must be one of {', '.join(PAIRING)}, got {pairing!r}")
    if not (np.isfinite(settle_time) and settle_time >= 0):
        raise RecordingError(f"settle_time must be a finite number >= 0 s, got {settle_time!r}")
    if isinstance(n_tensions, bool) or not isinstance(n_tensions, (int, np.integer)) or n_tensions < 1:
        raise RecordingError(f"n_tensions must be a positive integer, got {n_tensions!r}")
    src = bag_source(path)
    msgs, topics = _read_topics(src)
    seen = ", ".join(topics) or "none"
    commands = msgs.get(COMMAND_TOPIC) or []
    if not commands:
        raise RecordingError(
            f"{src}: no {COMMAND_TOPIC} messages (the commanded tensions; topics: {seen}); record the "
            "loop with trajectory_node bag_path while inverse_node runs"
        )
    meas_name = POSITION_TOPIC if msgs.get(POSITION_TOPIC) else POSE_TOPIC
    meas = msgs.get(meas_name) or []
    if not meas:
        raise RecordingError(
            f"{src}: no {POSITION_TOPIC} or {POSE_TOPIC} messages (the measurements; topics: {seen})"
        )
    lengths = {len(m.effort) for _, m in commands}
    if lengths != {n_tensions}:
        raise RecordingError(
            f"{src}: {COMMAND_TOPIC} carries {'/'.join(map(str, sorted(lengths)))} tensions per message, "
            f"the robot has {n_tensions}; a recording of another robot?"
        )
    c_log = np.array([t for t, _ in commands], dtype=np.int64)
    c_stamp = np.array([_ns(m.header.stamp) for _, m in commands], dtype=np.int64)
    effort = np.array([np.asarray(m.effort, float) for _, m in commands])
    _finite(COMMAND_TOPIC, effort, c_log, src)

    def point(m):
        p = m.point if meas_name == POSITION_TOPIC else m.pose.position
        return (p.x, p.y, p.z)

    m_log = np.array([t for t, _ in meas], dtype=np.int64)
    m_stamp = np.array([_ns(m.header.stamp) for _, m in meas], dtype=np.int64)
    pos = np.array([point(m) for _, m in meas], dtype=float)
    _finite(meas_name, pos, m_log, src)
    poses = msgs.get(POSE_TOPIC) or []
    quat = None
    if poses:
        q_log = np.array([t for t, _ in poses], dtype=np.int64)
        q_stamp = np.array([_ns(m.header.stamp) for _, m in poses], dtype=np.int64)
        q_all = np.array([(o.x, o.y, o.z, o.w) for o in (m.pose.orientation for _, m in poses)], float)
        _finite(POSE_TOPIC, q_all, q_log, src)
        quat = _pose_for(m_stamp, m_log, q_stamp, q_log, q_all) if meas_name == POSITION_TOPIC else q_all

    # pairing: the command each measurement shows
    order = np.argsort(c_stamp, kind="stable")
    k = np.searchsorted(c_stamp[order], m_stamp)
    k_ok = k < len(order)
    matched = np.zeros(len(m_stamp), bool)
    matched[k_ok] = c_stamp[order[k[k_ok]]] == m_stamp[k_ok]
    frac = float(matched.mean())
    same_clock = c_stamp.min() - 1_000_000_000 <= np.median(m_stamp) <= c_stamp.max() + 1_000_000_000
    mode = pairing
    if mode == "auto":
        mode = "stamp" if frac >= 0.5 else "time" if not matched.any() and same_clock else "refuse"
    if mode == "refuse" or (mode == "stamp" and not matched.any()):
        raise RecordingError(
            f"{src}: mismatched stamps: {int(matched.sum())} of {len(matched)} {meas_name} stamps are a "
            f"{COMMAND_TOPIC} stamp, and they lie {_span(m_stamp)} vs the commands' {_span(c_stamp)}; "
            "stamp each measurement with the command it shows, or with its capture time on the "
            "commands' clock"
        )
    dropped = dict.fromkeys(DROP_REASONS, 0)
    if mode == "stamp":
        cmd = np.where(matched, order[np.minimum(k, len(order) - 1)], -1)
        dropped["unpaired"] = int((cmd < 0).sum())
    else:
        cmd = np.searchsorted(c_log, m_log, side="right") - 1
        dropped["before_first_command"] = int((cmd < 0).sum())
    run = _runs(effort, tolerance)
    run_start = c_log[np.r_[0, np.flatnonzero(np.diff(run)) + 1]]
    ok = cmd >= 0
    m_run = np.where(ok, run[np.maximum(cmd, 0)], -1)
    # a dwell starts when its first command was recorded and, later if the plant (or the network) was
    # late, when its first measurement was: the plant applies a command when it receives it
    first_seen = np.full(len(run_start), np.iinfo(np.int64).max)
    np.minimum.at(first_seen, m_run[ok], m_log[ok])
    start = np.maximum(run_start, first_seen)
    settled = ok & (m_log - start[np.maximum(m_run, 0)] >= settle_time * 1e9)
    dropped["not_settled"] = int((ok & ~settled).sum())
    idx = np.flatnonzero(settled)
    if not idx.size:
        raise RecordingError(
            f"{src}: no settled sample: no command stood {settle_time:g} s ({len(run_start)} dwells in "
            f"{1e-9 * (c_log[-1] - c_log[0]):.1f} s of commands); play a plan with a dwell per point "
            "(waypoints_file) or lower settle_time"
        )
    groups = [idx] if keep == "all" else np.split(idx, np.flatnonzero(np.diff(m_run[idx])) + 1)
    if keep == "all":
        sel = idx
        position = pos[idx]
        q = None if quat is None or np.isnan(quat[idx]).any() else quat[idx]
    else:
        sel = np.array([g[-1] for g in groups])
        position = pos[sel] if keep == "last" else np.array([pos[g].mean(axis=0) for g in groups])
        q = None if quat is None else _group_quaternions(quat, groups, keep)
    dropped["dwell_repeats"] = int(idx.size - sel.size)
    order_t = np.argsort(m_stamp[sel], kind="stable")
    return {
        "stamp": 1e-9 * m_stamp[sel][order_t],
        "tensions": effort[cmd[sel]][order_t],
        "position": position[order_t],
        "quaternion": None if q is None else q[order_t],
        "dropped": {r: n for r, n in dropped.items() if n},
    }


def _span(ns: np.ndarray) -> str:
    return f"in [{1e-9 * ns.min():.3f}, {1e-9 * ns.max():.3f}] s"


def _pose_for(m_stamp, m_log, q_stamp, q_log, q_all) -> np.ndarray | None:
    """The orientation of each position measurement: the platform_pose with the same stamp recorded
    nearest in time (the simulator publishes both from one solve); a NaN row where none has its stamp
    (a pose the recorder lost), None if none has."""
    order = np.lexsort((q_log, q_stamp))  # by stamp, then recording time
    qs, ql = q_stamp[order], q_log[order]
    lo, hi = np.searchsorted(qs, m_stamp, "left"), np.searchsorted(qs, m_stamp, "right")
    if np.all(hi == lo):
        return None
    out = np.full((len(m_stamp), 4), np.nan)
    for i in range(len(m_stamp)):
        a, b = lo[i], hi[i]
        if a == b:
            continue
        j = a + int(np.searchsorted(ql[a:b], m_log[i]))
        if j == b or (j > a and m_log[i] - ql[j - 1] <= ql[j] - m_log[i]):
            j -= 1
        out[i] = q_all[order[j]]
    return out


def _group_quaternions(quat: np.ndarray, groups, keep: str) -> np.ndarray | None:
    """Each dwell's orientation from the measurements of it that have a pose (``keep`` 'last': the
    latest of them, 'mean': their mean); None if a dwell has none."""
    out = []
    for g in groups:
        rows = quat[g][~np.isnan(quat[g][:, 0])]
        if not len(rows):
            return None
        out.append(rows[-1] if keep == "last" else _mean_quaternion(rows))
    return np.array(out)


def _mean_quaternion(q: np.ndarray) -> np.ndarray:
    """Average of nearby unit quaternions (x, y, z, w), signs aligned with the first, normalised."""
    q = q * np.sign(q @ q[0])[:, None]
    m = q.mean(axis=0)
    return m / np.linalg.norm(m)


# ------------------------------------------------------------------------------------------ writing
def csv_header(n_tensions: int, with_quaternion: bool) -> list[str]:
    """Columns of a calibration CSV: stamp,t0..t{M-1},x,y,z[,qx,qy,qz,qw]."""
    cols = ["stamp", *(f"t{i}" for i in range(n_tensions)), "x", "y", "z"]
    return cols + (["qx", "qy", "qz", "qw"] if with_quaternion else [])


def write_csv(samples: dict, path) -> Path:
    """Write :func:`read_bag`'s samples as a calibration CSV (:func:`csv_header` columns; stamp s,
    tensions N, position m, quaternion x, y, z, w); returns the path."""
    t = np.asarray(samples["tensions"], float)
    q = samples.get("quaternion")
    cols = [np.asarray(samples["stamp"], float)[:, None], t, np.asarray(samples["position"], float)]
    if q is not None:
        cols.append(np.asarray(q, float))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ",".join(csv_header(t.shape[1], q is not None))
    fmt = ["%.9f"] + ["%.9g"] * (sum(c.shape[1] for c in cols) - 1)
    np.savetxt(path, np.hstack(cols), delimiter=",", header=header, comments="", fmt=fmt)
    return path


def summary(samples: dict) -> dict:
    """JSON-ready counts of :func:`read_bag`'s samples."""
    s = np.asarray(samples["stamp"])
    return {
        "samples": int(s.size),
        "dropped": dict(samples["dropped"]),
        "span_s": float(s[-1] - s[0]) if s.size else 0.0,
        "quaternion": samples["quaternion"] is not None,
    }


def main(argv=None) -> int:
    """``python -m pcr_core.recordings BAG [--csv FILE]``: the settled samples of a bag, counted."""
    ap = argparse.ArgumentParser(prog="python -m pcr_core.recordings", description=main.__doc__)
    ap.add_argument("bag", help="rosbag2 folder or .mcap file (trajectory_node bag_path)")
    ap.add_argument("--n-tensions", type=int, default=None, help="tensions per command (default: the bag's)")
    ap.add_argument("--settle-time", type=float, default=SETTLE_TIME_S, help="s (default %(default)s)")
    ap.add_argument("--keep", choices=KEEP, default="last", help="per dwell (default last)")
    ap.add_argument("--pairing", choices=PAIRING, default="auto")
    ap.add_argument("--csv", default=None, help="also write the samples to this CSV")
    ap.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = ap.parse_args(argv)
    try:
        n = args.n_tensions
        if n is None:
            msgs, _ = _read_topics(bag_source(args.bag))
            first = (msgs.get(COMMAND_TOPIC) or [(0, None)])[0][1]
            n = len(first.effort) if first is not None else 1
        s = read_bag(args.bag, n, settle_time=args.settle_time, keep=args.keep, pairing=args.pairing)
        out = summary(s)
        if args.csv:
            out["csv"] = str(write_csv(s, args.csv))
    except (PCRInputError, ValueError) as exc:
        print(f"pcr: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{out['samples']} settled samples over {out['span_s']:.1f} s; dropped "
            + (", ".join(f"{k} {v}" for k, v in out["dropped"].items()) or "none")
            + (f"; wrote {out['csv']}" if args.csv else "")
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
