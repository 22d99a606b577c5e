"""Last gate before a tension command leaves the node: finite, within bounds, slew-rate limited."""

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
