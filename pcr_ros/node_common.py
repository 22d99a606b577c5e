"""Plumbing shared by the three nodes: common parameters, QoS, cheap throttled rejects, the frame
check, per-window statistics, skipped-message counts, /diagnostics and garbage-collector control.

QoS policy (msgs_doc/README.md, "QoS"): commands and measurements are *latest wins*. Their
subscriptions are best-effort, volatile, keep-last ``qos_depth`` (default 1), so they match both
reliable and best-effort (sensor-data) publishers and a busy node works on the newest message, never
on a queue of stale ones; inverse_node's targets are reliable keep-last with a best-effort companion
(:class:`CommandInput`: a one-shot target is never lost). What the node's own publishers send is
reliable keep-last ``qos_depth`` (a reliable publisher serves reliable and best-effort subscribers).

Garbage collection (measured with ``pcr bench jitter``; numbers in docs/ros.md, "Real-time behaviour"):
after the nodes
are built, ``GcControl.start`` collects once, moves every surviving object to the permanent
generation (``gc.freeze()``) and disables the automatic collector; a timer collects the young
generations every ``GC_PERIOD_S`` and the whole (unfrozen) heap every ``GC_FULL_EVERY`` ticks, between
messages. Each pause is timed through ``gc.callbacks`` and reported in /diagnostics (``gc_*``).
"""

from __future__ import annotations

import gc
import os
import struct
import time

import numpy as np

from pcr_core.warmup import LATE
from pcr_ros import messages
from pcr_ros.params import Param

#: At most one warning per call site (key) every this many seconds.
WARN_THROTTLE_S = 2.0
#: Young-generation collection period, s, and a full collection every this many periods.
GC_PERIOD_S = 0.5
GC_FULL_EVERY = 60


def qos_depth_param(default: int = 1) -> Param:
    return Param(
        "qos_depth",
        default,
        "history depth of every topic (keep-last); 1 = latest wins: a busy "
        "node works on the newest command or measurement",
        range=(1, 10000),
        read_only=True,
    )


def diagnostics_param() -> Param:
    return Param(
        "diagnostics_period",
        1.0,
        "period of /diagnostics, s (also published at once on a timeout or a recovery)",
        range=(0.05, 60.0),
        read_only=True,
    )


def cpu_latency_param() -> Param:
    return Param(
        "cpu_dma_latency_us",
        -1,
        "real-time option: while the process runs, ask the kernel to keep "
        "every CPU out of idle states that take longer than this to leave, us (Linux PM QoS, "
        "/dev/cpu_dma_latency; 0 = the CPUs poll instead of halting: no wake-up penalty, more power). "
        "Needs write access to that device (root, or a udev rule); refused -> a warning and "
        "/diagnostics 'cpu_dma_latency'. -1 = leave the system's setting. See docs/ros.md, "
        "'Real-time behaviour'",
        range=(-1, 100000),
        read_only=True,
    )


def frame_param(description: str) -> Param:
    """``frame_id``: refused when empty (an empty frame would refuse every framed input)."""
    return Param("frame_id", "pcr_base", description, nonempty=True)


def _qos(depth: int, reliable: bool):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def input_qos(depth: int):
    """Command / measurement subscription: best-effort (matches reliable and best-effort publishers),
    volatile, keep-last ``depth``."""
    return _qos(depth, reliable=False)


def output_qos(depth: int):
    """What a node publishes: reliable, volatile, keep-last ``depth``."""
    return _qos(depth, reliable=True)


#: /diagnostics and robot_markers: reliable keep-last 10 (RViz and diagnostic aggregators' default).
DIAGNOSTICS_DEPTH = 10


def subscription(node, msg_type, topic: str, callback, qos):
    """``node.create_subscription`` without rclpy's default QoS-event handlers: each is a waitable
    the executor walks on every wake (what that costs: docs/ros.md, "Real-time behaviour"). Nothing is
    lost: a best-effort volatile subscription matches every publisher,
    and an incompatible peer reports the mismatch on its own side."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return node.create_subscription(
        msg_type,
        topic,
        callback,
        qos,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
    )


def publisher(node, msg_type, topic: str, qos):
    """``node.create_publisher`` without the default QoS-event handlers (see :func:`subscription`;
    a subscriber asking more than a reliable volatile publisher offers logs it)."""
    from rclpy.event_handler import PublisherEventCallbacks

    return node.create_publisher(
        msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(use_default_callbacks=False)
    )


class CommandInput:
    """A command subscription that loses no one-shot message and still hears best-effort publishers.

    A best-effort subscription drops whatever a new publisher writes before this side has matched it
    (DDS discovery is asymmetric: ``ros2 topic pub --once`` publishes as soon as *its* side sees our
    subscription, then exits 0.1 s later; measured: 3 of 20 such targets lost). So the subscription is
    reliable, keep-last ``depth`` (still latest wins: a keep-last reliable reader is overwritten, never
    queued, and never blocks the writer), and a best-effort companion subscription (same callback)
    exists while :meth:`refresh` finds a best-effort publisher on the topic (it cannot match the
    reliable one). A sample that arrives through both (a reliable publisher matches both) is delivered
    once: recent (source timestamp, sequence number) pairs are remembered."""

    RECENT = 16

    def __init__(self, node, msg_type, topic: str, callback, depth: int):
        self._node, self._type, self._callback, self._depth = node, msg_type, callback, int(depth)
        self._recent = []
        self.sub = subscription(node, msg_type, topic, self._on, _qos(depth, reliable=True))
        self.topic_name = self.sub.topic_name
        self._best_effort = None

    def _on(self, msg, info):
        if self._best_effort is not None:  # duplicates are possible only while both exist
            key = (info.get("source_timestamp"), info.get("publication_sequence_number"))
            if key in self._recent:
                return
            self._recent.append(key)
            if len(self._recent) > self.RECENT:
                del self._recent[0]
        self._callback(msg, info)

    def refresh(self) -> list:
        """Create / destroy the best-effort companion after the ROS graph; returns the topic's
        publishers (rclpy TopicEndpointInfo)."""
        from rclpy.qos import ReliabilityPolicy

        infos = self._node.get_publishers_info_by_topic(self.topic_name)
        best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
        if best_effort and self._best_effort is None:
            self._best_effort = subscription(
                self._node, self._type, self.topic_name, self._on, _qos(self._depth, reliable=False)
            )
        elif not best_effort and self._best_effort is not None:
            self._node.destroy_subscription(self._best_effort)
            self._best_effort, self._recent = None, []
        return infos


def frame_ok(frame: str, expected: str) -> bool:
    """A stamped input is accepted in the expected frame or with an empty frame_id (no TF look-up)."""
    return not frame or frame == expected


def framed_point(msg, expected_frame: str, report: "Reporter", what: str):
    """A PointStamped input's point (3,) m, or None after ``report`` refused it (counted ``rejected``,
    one throttled line naming ``what``): a frame other than ``expected_frame`` (:func:`frame_ok`), or
    not three finite numbers."""
    frame = msg.header.frame_id
    if not frame_ok(frame, expected_frame):
        report.reject("rejected", lambda: f"{what} in frame {frame!r}, expected {expected_frame!r}")
        return None
    try:
        return messages.point_array(msg.point)
    except messages.BadMessage as exc:
        report.reject("rejected", f"{what}: {exc}")
        return None


class Reporter:
    """Counts and throttled warnings for refused inputs and notable events.

    ``reject(key, reason)`` increments ``counts[key]`` and logs "<key> <reason>" (``reason``: a string or
    a callable that builds it) at most once per key every ``WARN_THROTTLE_S``: the time check comes first,
    so a refused
    message costs a dict update and a clock read, not rclpy's logger (which inspects the call stack on
    every call, even when its own throttle suppresses the output).
    """

    def __init__(self, node, counts: dict, throttle_s: float = WARN_THROTTLE_S):
        self.counts = counts
        self._logger = node.get_logger()
        self._throttle = float(throttle_s)
        self._next = {}

    def reject(self, key: str, reason, suffix: str = "") -> None:
        self.counts[key] += 1
        self.warn(key, reason, suffix)

    def warn(self, key: str, reason, suffix: str = "") -> None:
        now = time.monotonic()
        if now < self._next.get(key, 0.0):
            return
        self._next[key] = now + self._throttle
        text = reason() if callable(reason) else str(reason)
        self._logger.warning(f"{key} {text}{suffix}")


def tick_awake(clock, now_s: float, report: Reporter, timeouts: str) -> None:
    """The node's periodic tick on its :class:`pcr_ros.safety.AwakeClock` (monotonic ``now_s``, s): a
    stall is counted (``stalls``) and logged (throttled); ``timeouts`` names what it does not count for."""
    gap = clock.tick(now_s)
    if gap:
        report.reject(
            "stalls",
            lambda: (
                f"(no timer tick for {gap:.3g} s: the process did not run, e.g. not scheduled, a long "
                f"callback, a GC pause or SIGSTOP): only {clock.max_gap:.3g} s of it counts as input "
                f"silence ({timeouts})"
            ),
        )


class Window:
    """Durations (or any samples) of one diagnostics window; ``take()`` returns stats in ms and resets."""

    __slots__ = ("_values",)

    def __init__(self):
        self._values = []

    def add(self, seconds: float) -> None:
        self._values.append(seconds)

    def __len__(self):
        return len(self._values)

    def take(self, prefix: str) -> dict:
        v, self._values = np.asarray(self._values) * 1e3, []
        if not v.size:
            return {f"{prefix}_{k}": 0.0 for k in ("mean", "p50", "p99", "max", "last")}
        p50, p99 = np.percentile(v, (50, 99))
        return {
            f"{prefix}_mean": float(v.mean()),
            f"{prefix}_p50": float(p50),
            f"{prefix}_p99": float(p99),
            f"{prefix}_max": float(v.max()),
            f"{prefix}_last": float(v[-1]),
        }


class SkipCounter:
    """Messages a keep-last subscription never delivered, from the publication sequence numbers
    (rmw message info): a jump of k counts k - 1 skipped. A number that goes back (another publisher,
    a restarted one) restarts the count from it."""

    __slots__ = ("skipped", "_last")

    def __init__(self):
        self.skipped = 0
        self._last = None

    def update(self, info) -> None:
        seq = info.get("publication_sequence_number") if info else None
        if seq is None:
            return
        last, self._last = self._last, seq
        if last is not None and seq > last + 1:
            self.skipped += seq - last - 1


def stamp_s(stamp) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


_late_warned = [""]  # the late compile / import last warned about (once each)


def publish_diagnostics(node, pub, what: str, level: str, message: str, values: dict) -> None:
    """One DiagnosticStatus named '<node fqn>: <what>' with ``values``, the process's GC figures and
    its late compiles / imports since start-up (``late_compiles``, ``late_imports``, ``late_first``:
    any makes the status WARN, naming the first, and logs it once)."""
    values = dict(values)
    values.update(GC.stats())
    values.update(CPU_LATENCY.stats())
    late = LATE.stats()
    values.update(late)
    if late["late_compiles"] or late["late_imports"]:
        text = (
            f"{late['late_compiles']} compiles and {late['late_imports']} imports after start-up, "
            f"the first: {late['late_first']}"
        )
        if level == "ok":
            level, message = "warn", text
        if _late_warned[0] != late["late_first"]:
            _late_warned[0] = late["late_first"]
            node.get_logger().warning(text)
    pub.publish(
        messages.diagnostic_array_msg(
            node.get_clock().now().to_msg(),
            f"{node.get_fully_qualified_name()}: {what}",
            "pcr_ros",
            level,
            message,
            values,
        )
    )


class GcControl:
    """Process-wide collector policy and pause statistics (see the module docstring)."""

    def __init__(self):
        self.pauses = 0
        self.pause_s_total = 0.0
        self.pause_s_max = 0.0
        self.collected = 0
        self._t = None
        self._ticks = 0
        self._started = False
        self.frozen = (
            0  # objects moved to the permanent generation (counted once: get_freeze_count walks them)
        )

    def _callback(self, phase, info):
        if phase == "start":
            self._t = time.perf_counter()
        elif self._t is not None:
            dt = time.perf_counter() - self._t
            self._t = None
            self.pauses += 1
            self.pause_s_total += dt
            self.pause_s_max = max(self.pause_s_max, dt)
            self.collected += int(info.get("collected", 0))

    def start(self, node=None, policy: str = "timer") -> None:
        """Freeze the start-up heap; ``policy`` 'timer': automatic collection off, collections on a
        timer of ``node``; 'freeze': automatic collection stays on (after the freeze); 'default':
        Python's collector untouched (pauses still timed, for comparison)."""
        if policy != "default":
            gc.collect()  # the start-up heap (not a pause of the message path: not counted)
            gc.freeze()
            self.frozen = gc.get_freeze_count()
        if not self._started:
            gc.callbacks.append(self._callback)
            self._started = True
        if policy == "timer" and node is not None:
            gc.disable()
            node.create_timer(GC_PERIOD_S, self._tick)
        else:
            gc.enable()

    def _tick(self) -> None:
        self._ticks += 1
        gc.collect(2 if self._ticks % GC_FULL_EVERY == 0 else 1)

    def stop(self) -> None:
        gc.enable()

    def stats(self) -> dict:
        return {
            "gc_pauses": self.pauses,
            "gc_pause_ms_max": self.pause_s_max * 1e3,
            "gc_pause_ms_total": self.pause_s_total * 1e3,
            "gc_frozen_objects": self.frozen,
        }


GC = GcControl()


class CpuLatencyRequest:
    """Process-wide PM QoS request on ``/dev/cpu_dma_latency`` (the kernel's cpuidle governor keeps
    every CPU out of idle states whose exit latency exceeds the value while the file stays open; the
    request ends with the process). On virtual machines a halted CPU also loses its caches to the
    host, so code run after a sleep is slower (figures: docs/ros.md, "Real-time behaviour"). Several
    nodes in one process
    share the file; the lowest value asked for is held."""

    PATH = "/dev/cpu_dma_latency"

    def __init__(self):
        self._fd = None
        self.value_us = None  # held request, us
        self.error = None

    def request(self, value_us: int, logger=None) -> bool:
        """Hold ``value_us`` (>= 0; negative: nothing asked). False (reason in ``error``) if refused."""
        value_us = int(value_us)
        if value_us < 0 or (self.value_us is not None and self.value_us <= value_us):
            return True  # nothing asked, or an equal or lower value is already held
        try:
            if self._fd is None:
                self._fd = os.open(self.PATH, os.O_WRONLY)
            os.write(self._fd, struct.pack("i", value_us))  # a new value replaces the file's request
            self.value_us, self.error = value_us, None
            return True
        except OSError as exc:
            self.error = f"{self.PATH}: {exc.strerror or exc}"
            if logger is not None:
                logger.warning(
                    f"cpu_dma_latency_us {value_us} not applied ({self.error}): the CPUs may halt "
                    "between messages (write access to the device is needed)"
                )
            return False

    def release(self) -> None:
        """End the request (also done by the kernel when the process ends)."""
        if self._fd is not None:
            os.close(self._fd)
        self._fd, self.value_us = None, None

    @classmethod
    def current_us(cls) -> int | None:
        """The system's effective latency limit, us (None if the device cannot be read)."""
        try:
            with open(cls.PATH, "rb") as f:
                return struct.unpack("i", f.read(4))[0]
        except OSError:
            return None

    def stats(self) -> dict:
        if self.value_us is not None:
            return {"cpu_dma_latency": f"{self.value_us} us held"}
        return {"cpu_dma_latency": f"refused: {self.error}" if self.error else "system setting"}


CPU_LATENCY = CpuLatencyRequest()
