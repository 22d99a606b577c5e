"""Last gate before a tension command leaves the node (finite, within bounds, slew-rate limited), and
the judge of input timeouts on the time a node was awake to hear its inputs (``AwakeClock``)."""

from __future__ import annotations

import math

import numpy as np


class TensionGuard:
    """Clamp commands to [lo, hi] and to ``max_rate`` N/s of change from the previous command.

    The allowed step is ``max_rate * min(time since the previous command, max_interval)``: idle time
    banks no step, so after any pause one command moves at most ``max_rate * max_interval`` (the
    node ramps the rest on a timer). The previous command starts at ``lo`` (a robot starts slack) at
    construction time, or at the actuator's measured tensions (:meth:`start_from`), so the first
    command is limited too. The caller reads ``now_s`` at publication: the step is bounded by the
    time between publications. ``max_rate == 0`` disables the slew limit.
    """

    def __init__(self, lo, hi, max_rate: float, now_s: float, max_interval: float = 0.02):
        if not (np.isfinite(max_interval) and max_interval > 0):
            raise ValueError("max_interval must be > 0 s")
        self.max_interval = float(max_interval)
        self.configure(lo, hi, max_rate)
        self.last = self.lo.copy()
        self.last_time = float(now_s)

    def configure(self, lo, hi, max_rate: float) -> None:
        lo = np.asarray(lo, float).reshape(-1)
        hi = np.asarray(hi, float).reshape(-1)
        if (
            lo.shape != hi.shape
            or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)))
            or np.any(lo > hi)
        ):
            raise ValueError("tension bounds must be finite with lo <= hi")
        if not (np.isfinite(max_rate) and max_rate >= 0):
            raise ValueError("max slew rate must be finite and >= 0")
        self.lo, self.hi, self.max_rate = lo, hi, float(max_rate)

    def limit(self, t: np.ndarray, now_s: float) -> tuple[np.ndarray, bool]:
        """(safe command, whether it was slew-limited). ``t`` must be finite (checked by the caller)."""
        # np.minimum/np.maximum: a fraction of np.clip's overhead on one value per tendon (hot path)
        lo, hi = self.lo, self.hi
        out = np.minimum(np.maximum(np.asarray(t, float), lo), hi)
        limited = False
        if self.max_rate > 0:
            step = self.max_rate * min(max(float(now_s) - self.last_time, 0.0), self.max_interval)
            slewed = np.minimum(np.maximum(out, self.last - step), self.last + step)
            limited = not (slewed == out).all()
            if limited:  # the previous command may predate a bounds change: bounds win
                out = np.minimum(np.maximum(slewed, lo), hi)
        if not math.isfinite(sum(out.tolist())):  # cannot happen with finite input; never publish NaN
            raise ValueError("non-finite command")
        return out, limited

    def clip(self, t: np.ndarray) -> np.ndarray:
        """``t`` within [lo, hi] (bounds win over the slew limit, e.g. after a bounds change)."""
        return np.minimum(np.maximum(np.asarray(t, float), self.lo), self.hi)

    def start_from(self, t, now_s: float) -> None:
        """Start the slew limit from the actuator's measured tensions ``t`` (N, finite) at ``now_s``
        instead of ``lo``: a (re)started node ramps from where the actuator is. Outside [lo, hi] the
        bounds win at the first command."""
        t = np.asarray(t, float).reshape(-1)
        if t.shape != self.lo.shape or not np.all(np.isfinite(t)):
            raise ValueError(f"measured tensions must be {self.lo.size} finite values")
        self.commit(t, now_s)

    def commit(self, t: np.ndarray, now_s: float) -> None:
        self.last = np.asarray(t, float).copy()
        self.last_time = float(now_s)


class AwakeClock:
    """Monotonic time minus the node's own stalls, s: the time the node was awake to hear its inputs.

    A timeout means an input went silent while the node was listening. When the process itself does
    not run (not scheduled, a long callback, a GC pause, SIGSTOP), what is published to it waits unread
    in its queues, and rclpy runs a ready timer before the subscriptions of the same wake: the first
    tick after a stall would judge a silence the node never heard. So the node's periodic timer calls
    :meth:`tick` every ``period_s``, and a gap between two ticks longer than :attr:`max_gap` is a
    stall: only ``max_gap`` of it counts as awake time. :attr:`max_gap` is half the shortest input
    timeout judged on this clock (:meth:`judge`), at least two periods: after a stall of any length
    the node stays awake for the rest of the timeout (at least half of it, less the silence before
    the stall) to take what was queued before a verdict; a silence without a stall times out within
    its timeout + one tick, and one spanning a stall at most ``timeout - max_gap`` after it ends.
    :meth:`read` also discounts a stall no tick has counted yet (an input callback that runs before
    the first tick after it). The clock starts at the first tick (the time a node takes to start
    spinning is no stall)."""

    def __init__(self, period_s: float, timeouts_s=()):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError("period_s must be > 0 s")
        self.period = float(period_s)
        self.judge(*timeouts_s)
        self._t_tick = None  # the previous tick, monotonic s (None: no tick yet)
        self._stalled = 0.0  # stall time counted so far, s
        self.stalls = 0  # tick gaps taken for stalls
        self.longest_stall_s = 0.0  # the longest such gap, s

    def judge(self, *timeouts_s: float) -> None:
        """The input timeouts judged on this clock, s (0 = off): :attr:`max_gap` follows them."""
        on = [float(t) for t in timeouts_s if t > 0]
        self.max_gap = max(2.0 * self.period, 0.5 * min(on)) if on else 2.0 * self.period

    def _uncounted(self, now_s: float) -> float:
        return 0.0 if self._t_tick is None else max(0.0, now_s - self._t_tick - self.max_gap)

    def read(self, now_s: float) -> float:
        """Awake time at monotonic ``now_s``, s (non-decreasing between readings at one ``max_gap``)."""
        return now_s - self._stalled - self._uncounted(now_s)

    def tick(self, now_s: float) -> float:
        """The node's periodic tick at ``now_s``: the gap since the previous tick if it was a stall
        (counted), else 0.0."""
        stall = self._uncounted(now_s)
        gap = 0.0 if self._t_tick is None else now_s - self._t_tick
        self._t_tick = float(now_s)
        if stall <= 0.0:
            return 0.0
        self._stalled += stall
        self.stalls += 1
        self.longest_stall_s = max(self.longest_stall_s, gap)
        return gap


class Silence:
    """Awake time since an input was last heard, s, on an :class:`AwakeClock`."""

    __slots__ = ("clock", "_heard")

    def __init__(self, clock: AwakeClock):
        self.clock = clock
        self._heard = None  # awake time of the last input (None: never heard)

    def heard(self, now_s: float) -> None:
        self._heard = self.clock.read(now_s)

    def seconds(self, now_s: float) -> float:
        """Awake seconds since the last input (inf if none came)."""
        return math.inf if self._heard is None else max(0.0, self.clock.read(now_s) - self._heard)

    def exceeds(self, timeout_s: float, now_s: float) -> bool:
        """An input was heard, and none for longer than ``timeout_s`` (> 0; 0 = off) of awake time."""
        return timeout_s > 0 and self._heard is not None and self.seconds(now_s) > timeout_s
