"""Runs recorded the ROS way: a rosbag2 (MCAP) recorder inside a node, reading a recording back, and
the tracking figures of a run (``pcr plot-run``).

The recorder subscribes to the run's topics with ``raw=True`` and writes the serialized CDR messages as
they arrive (no conversion), with the receive time of the node's clock as log time, through the pure
Python ``rosbags`` writer. The result is a rosbag2 directory (``metadata.yaml`` + one ``.mcap``) that
``ros2 bag info/play``, Foxglove and PlotJuggler open.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcr_core.recordings import bag_source  # the one reader of a recording path
from pcr_ros.messages import typestore

#: topic -> message type recorded by default (relative names resolve in the node's namespace)
RUN_TOPICS = {
    "target": "geometry_msgs/msg/Point",
    "target_stamped": "geometry_msgs/msg/PointStamped",
    "tensions": "std_msgs/msg/Float64MultiArray",
    "tension_state": "sensor_msgs/msg/JointState",
    "platform_position": "geometry_msgs/msg/PointStamped",
    "platform_pose": "geometry_msgs/msg/PoseStamped",
    "platform_position_sampled": "geometry_msgs/msg/PointStamped",
    "tracking_error": "geometry_msgs/msg/Vector3Stamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def _message_class(msgtype: str):
    import importlib

    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class BagRecorder:
    """Record ``topics`` seen by ``node`` into a new rosbag2 MCAP bag at ``path`` (a directory).

    Refuses an existing ``path`` (like ``ros2 bag record``). Subscriptions are reliable with a deep
    queue, so a short burst is not dropped. ``close()`` finishes the bag (call it before the node is
    destroyed; without it the MCAP file has no summary and ``metadata.yaml`` is missing).
    """

    def __init__(self, node, path, topics: dict[str, str] | None = None, depth: int = 1000):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag_path {self.path} exists already; choose a new name")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._node = node
        self._lock = threading.Lock()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self.counts: dict[str, int] = {}
        store = typestore()
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self._subs = []  # (subscription, connection)
        for topic, msgtype in (topics or RUN_TOPICS).items():
            name = node.resolve_topic_name(topic)
            conn = self._writer.add_connection(name, msgtype, typestore=store)
            self.counts[name] = 0
            sub = node.create_subscription(
                _message_class(msgtype), topic, lambda raw, c=conn: self._write(c, raw), qos, raw=True
            )
            self._subs.append((sub, conn))
        node.get_logger().info(f"recording {len(self._subs)} topics to {self.path} (rosbag2, MCAP)")

    def _write(self, connection, raw: bytes) -> None:
        with self._lock:
            if self._writer is None:
                return
            self._write_locked(connection, raw)

    def _write_locked(self, connection, raw: bytes) -> None:
        self._writer.write(connection, self._node.get_clock().now().nanoseconds, raw)
        self.counts[connection.topic] += 1

    def close(self) -> dict[str, int]:
        """Stop recording and finish the bag; returns messages per topic. Messages already delivered
        to a subscription but not yet taken by the executor are written first (a node that records
        its own topics closes right after its last publications: they must not be lost)."""
        with self._lock:
            if self._writer is not None:
                for sub, conn in self._subs:
                    while True:
                        try:
                            with sub.handle:
                                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        except Exception:  # the context is shut down (a signal): nothing more to take
                            break
                        if taken is None:
                            break
                        self._write_locked(conn, taken[0])
                    self._node.destroy_subscription(sub)
                self._writer.close()
                self._writer = None
        return dict(self.counts)


# ------------------------------------------------------------------------------------ reading
def read_bag(path) -> dict[str, list[tuple[int, object]]]:
    """Messages of a rosbag2 bag by topic: [(log time ns, deserialized message), ...] in time order.

    ``path``: see :func:`bag_source`. A damaged or truncated file is a ValueError naming it.
    """
    from rosbags.highlevel import AnyReader

    src = bag_source(path)
    out: dict[str, list] = {}
    try:
        with AnyReader([src], default_typestore=typestore()) as reader:
            for conn in reader.connections:
                out.setdefault(conn.topic, [])
            for conn, t, raw in reader.messages():
                out[conn.topic].append((t, reader.deserialize(raw, conn.msgtype)))
    except OSError as exc:
        raise ValueError(f"{src}: cannot read the recording ({exc.strerror or exc})") from None
    except Exception as exc:  # rosbags' reader errors: a damaged, truncated or foreign file
        reason = str(exc).rstrip(".") or type(exc).__name__
        if "magic" in reason.lower() or "truncat" in reason.lower():
            reason += "; the .mcap file is truncated or damaged (a recording that was not closed?)"
        raise ValueError(f"{src}: cannot read the recording ({reason})") from None
    return out


@dataclass
class RunSamples:
    """A tracking run: time (N,) s from the first sample, target (N, 3) m and measured (N, 3) m;
    optionally ``model_error`` (N,) m, the error against each measurement's own (stamp-paired) setpoint."""

    time: np.ndarray
    target: np.ndarray
    measured: np.ndarray
    model_error: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """measured - target (N, 3), m."""
        return self.measured - self.target


def _stamp_s(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _topic(msgs: dict, name: str) -> list:
    """Messages of topic ``name`` in any namespace (``/name`` or ``/ns/name``)."""
    return next((v for k, v in msgs.items() if k == f"/{name}" or k.endswith(f"/{name}")), [])


def samples_from_bag(path) -> RunSamples:
    """Samples of a recorded run: each ``tracking_error`` (measured - target, published by the
    trajectory node for every measurement) with the ``platform_position`` it was computed from: the
    one with the same stamp, else the latest one recorded before it."""
    msgs = read_bag(path)
    errors, positions = _topic(msgs, "tracking_error"), _topic(msgs, "platform_position")
    if not errors or not positions:
        raise ValueError(f"{path}: no tracking_error / platform_position messages to plot")
    pos = np.array([[m.point.x, m.point.y, m.point.z] for _, m in positions])
    by_stamp = {_stamp_s(m.header): i for i, (_, m) in enumerate(positions)}
    log_pos = np.array([t for t, _ in positions])
    idx = np.array(
        [by_stamp.get(_stamp_s(m.header), np.searchsorted(log_pos, t, side="right") - 1) for t, m in errors]
    ).clip(0, len(pos) - 1)
    err = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in errors])
    t = np.array([_stamp_s(m.header) for _, m in errors])
    measured = pos[idx]
    return RunSamples(t - t[0], measured - err, measured)


def samples_from_csv(path) -> RunSamples:
    """Samples of the trajectory node's ``output_csv`` (columns by name: time_s, target_{x,y,z}_m,
    measured_{x,y,z}_m, optionally model_error_m)."""
    path = Path(path)
    try:
        with path.open(encoding="utf-8") as f:
            header = f.readline().strip().split(",")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a tracking CSV (binary content)") from None
    need = ["time_s"] + [f"{w}_{c}_m" for w in ("target", "measured") for c in "xyz"]
    if not set(need) <= set(header):
        raise ValueError(f"{path}: not a tracking CSV (needs columns {', '.join(need)})")
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if not len(a) or a.shape[1] != len(header):
        raise ValueError(f"{path}: no samples")
    col = {name: i for i, name in enumerate(header)}
    pick = lambda *names: a[:, [col[n] for n in names]]  # noqa: E731
    model = a[:, col["model_error_m"]] if "model_error_m" in col else None
    return RunSamples(
        a[:, 0] - a[0, 0],
        pick("target_x_m", "target_y_m", "target_z_m"),
        pick("measured_x_m", "measured_y_m", "measured_z_m"),
        model,
    )


def load_run(path) -> RunSamples:
    """A run from a rosbag2 directory / .mcap file or a tracking CSV."""
    p = Path(path)
    if p.suffix == ".csv":
        return samples_from_csv(p)
    return samples_from_bag(p)


# ------------------------------------------------------------------------------------ figure
def _hidden(a: np.ndarray, b: np.ndarray, fraction: float = 0.005) -> bool:
    """True if line b lies under line a at plot scale (within ``fraction`` of the data's span)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        return False
    span = float(np.ptp(np.concatenate([a[ok], b[ok]]))) or 1.0
    return float(np.abs(a[ok] - b[ok]).max()) <= fraction * span


def _target_and_achieved(a, xt, yt, xm, ym, diff, xy: bool = False) -> None:
    """Target (dashed) and achieved lines with a legend that names no line hidden under another;
    the scale is the plotted data's span (both coordinates for a path ``xy``, else y only)."""
    span = float(np.ptp(np.concatenate([yt, ym])))
    if xy:
        span = max(span, float(np.ptp(np.concatenate([xt, xm]))))
    span = max(span, 1e-12)
    gap = float(np.abs(diff).max()) if np.size(diff) else 0.0
    if gap <= 0.005 * span:  # achieved on the target at this scale: one line, one entry
        a.plot(xm, ym, "C0", lw=1, label=f"achieved = target (within {gap:.3g} mm)")
    else:
        a.plot(xt, yt, "k--", lw=1, label="target")
        a.plot(xm, ym, "C0", lw=1, label="achieved")
    a.legend(loc="upper right", fontsize=8)


def plot_run(run: RunSamples, file, title: str = "") -> Path:
    """The tracking figure: top view (x, y), height z over time, error norm and per-axis error over time."""
    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()
    t, tgt, meas, err = run.time, run.target * 1e3, run.measured * 1e3, run.error * 1e3
    norm = np.linalg.norm(err, axis=1)
    rms = float(np.sqrt(np.mean(norm**2)))
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    a = ax[0, 0]
    _target_and_achieved(a, tgt[:, 0], tgt[:, 1], meas[:, 0], meas[:, 1], meas[:, :2] - tgt[:, :2], xy=True)
    a.set(xlabel="x [mm]", ylabel="y [mm]", title="platform path, top view (base frame)")
    a.axis("equal")
    a = ax[0, 1]
    _target_and_achieved(a, t, tgt[:, 2], t, meas[:, 2], meas[:, 2] - tgt[:, 2])
    a.set(xlabel="time [s]", ylabel="z [mm]", title="height over time")
    a = ax[1, 0]
    paired = run.model_error * 1e3 if run.model_error is not None else None
    if paired is not None and np.isfinite(paired).any():
        if _hidden(norm, paired):  # one line under the other: one legend entry says both
            a.plot(t, norm, "C3", lw=1, label="vs latest and vs its own setpoint (equal at this scale)")
        else:
            a.plot(t, norm, "C3", lw=1, label="vs latest setpoint")
            a.plot(t, paired, "C2", lw=1, label="vs its own setpoint (stamp-paired)")
        a.legend(loc="upper right", fontsize=8)
    else:
        a.plot(t, norm, "C3", lw=1)
    a.set(
        xlabel="time [s]",
        ylabel="|error| [mm]",
        title=f"tracking error: RMS {rms:.3f} mm, max {norm.max():.3f} mm",
    )
    a = ax[1, 1]
    for i, axis in enumerate("xyz"):
        a.plot(t, err[:, i], f"C{i}", lw=1, label=f"{axis}: RMS {np.sqrt(np.mean(err[:, i] ** 2)):.3f} mm")
    a.set(xlabel="time [s]", ylabel="error [mm]", title="per-axis error (achieved - target)")
    a.legend(loc="upper right", fontsize=8)
    for a in ax.flat:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return save_figure(fig, file, dpi=110)
