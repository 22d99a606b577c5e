"""inverse_node's operator state and measured-tension monitor, without ROS (no clock: times are passed in).

- :class:`OperatorGate`: the ``~/enable`` and ``~/release`` services' state. While disabled, or released
  and no target accepted since, the output is held off: the node ramps it to ``tension_min``.
- :class:`TensionMonitor`: each published command (time s, tensions N) against each measured tension
  sample (the load cells' ``measured_tensions``, stamped at its sample time): per tendon the error
  ``measured - command in force at the sample's stamp`` (mean, RMS, largest magnitude over a window,
  N) and the lag of the measured tensions behind the commands (s), estimated by least-squares time
  alignment: the pure delay ``d`` in ``0, LAG_STEP_S, ..., LAG_MAX_S`` that minimises the variance
  (over the samples, summed over the tendons) of ``measured(t) - command(t - d)``. The mean is
  removed per tendon, so a constant bias does not move the estimate (it is the mean error); the
  minimiser of that variance is the maximiser of the cross-correlation of the two signals at equal
  energy. The lag's sums span the recent windows (each window's weight multiplied by LAG_MEMORY at
  every new window): a window cut through a step response alone would bias it towards the time since
  the step. No lag (None) while the measured tensions did not move or no delay fits better than another.
- :func:`beyond`: the tendons whose measured tension lies outside the bounds widened by a margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Lag candidates: 0 to LAG_MAX_S in steps of LAG_STEP_S, s.
LAG_MAX_S = 0.5
LAG_STEP_S = 0.005
#: A window shows a lag when the alignment cost varies by more than this across the delays, N^2
#: (a command that moved by a few hundredths of a newton or more).
MIN_CONTRAST_N2 = 1e-4
#: Weight of the previous windows in the lag's sums, per window (0 = this window only).
LAG_MEMORY = 0.8
#: Distinct commands remembered (older ones than the largest lag are dropped first).
HISTORY_CAPACITY = 4096


class OperatorGate:
    """``~/enable`` and ``~/release``. ``mark`` is the caller's marker of its last accepted target (any
    value that changes with each accepted target, e.g. its receive time; None before the first)."""

    def __init__(self):
        self.enabled = True
        self._released = False
        self._mark = None  # the last accepted target's marker at the release

    def release(self, mark) -> None:
        """Hold the output off until a target newer than ``mark`` is accepted."""
        self._released, self._mark = True, mark

    def set_enabled(self, on: bool, mark) -> bool:
        """Enable or disable; True if the state changed. Enabling again keeps the output released
        until the next accepted target (a target refused while disabled is never acted on)."""
        on = bool(on)
        if on == self.enabled:
            return False
        self.enabled = on
        if on:
            self.release(mark)
        return True

    def released(self, mark) -> bool:
        """Released by ``~/release`` (or by a disable) and no target accepted since."""
        if self._released and mark != self._mark:
            self._released = False
        return self._released

    def held_off(self, mark) -> bool:
        """The output goes to tension_min instead of the targets' answers."""
        return not self.enabled or self.released(mark)

    def state(self, mark, at_min: bool) -> str:
        """``tracking``, ``releasing``, ``released``, ``disabled, releasing`` or ``disabled, released``
        (``at_min``: the published command is at tension_min, or nothing was published)."""
        if not self.held_off(mark):
            return "tracking"
        where = "released" if at_min else "releasing"
        return where if self.enabled else f"disabled, {where}"


def beyond(measured, lo, hi, margin: float) -> np.ndarray:
    """Indices of the tendons whose ``measured`` tension (N) lies outside ``[lo - margin, hi + margin]``."""
    m = np.asarray(measured, float)
    return np.flatnonzero((m < np.asarray(lo) - margin) | (m > np.asarray(hi) + margin))


@dataclass
class WindowStats:
    """One window of :class:`TensionMonitor` (per tendon arrays in tension order, N; lag in s)."""

    samples: int  # measured samples paired with a command
    mean: np.ndarray  # signed mean error (measured - commanded): the bias, N
    rms: np.ndarray  # RMS error, N
    max: np.ndarray  # largest |error|, N
    lag_s: float | None  # over the recent windows; None: the measured tensions did not move, or no sample
    beyond: int  # measured samples with a tension outside the bounds + margin

    def values(self) -> dict:
        """The window as /diagnostics values (msgs_doc/README.md, inverse_node)."""

        def fmt(a):
            return str(np.round(a, 4).tolist()) if self.samples else "n/a"

        return {
            "measured_in_window": self.samples,
            "measured_beyond_in_window": self.beyond,
            "tension_error_mean_N": fmt(self.mean),
            "tension_error_rms_N": fmt(self.rms),
            "tension_error_max_N": fmt(self.max),
            "tension_lag_ms": "n/a" if self.lag_s is None else f"{self.lag_s * 1e3:.1f}",
        }


class TensionMonitor:
    """Commanded vs measured tensions (module docstring); O(delays x tendons) per measured sample."""

    def __init__(
        self,
        n: int,
        lag_max_s: float = LAG_MAX_S,
        lag_step_s: float = LAG_STEP_S,
        capacity: int = HISTORY_CAPACITY,
    ):
        if n < 1 or not lag_step_s > 0 or lag_max_s < 0 or capacity < 2:
            raise ValueError("TensionMonitor needs n >= 1, lag_step_s > 0, lag_max_s >= 0, capacity >= 2")
        self.n = int(n)
        self.lags = np.arange(int(round(lag_max_s / lag_step_s)) + 1) * float(lag_step_s)  # s
        self._t = np.empty(int(capacity))  # command times, s, non-decreasing
        self._v = np.empty((int(capacity), self.n))  # the command from that time on, N
        self._k = 0  # commands held
        self.unpaired = 0  # measured samples before any command
        L = self.lags.size
        # the lag's sums over the recent windows: s1, s2 (L, n), measured m1, m2 (n,), weight
        self._lag = [np.zeros((L, self.n)), np.zeros((L, self.n)), np.zeros(self.n), np.zeros(self.n), 0.0]
        self._clear()

    def _clear(self) -> None:
        L = self.lags.size
        self._count = 0
        self._s1 = np.zeros((L, self.n))  # sum of residuals per delay and tendon
        self._s2 = np.zeros((L, self.n))  # sum of squared residuals
        self._m1 = np.zeros(self.n)  # sum of the measured tensions
        self._m2 = np.zeros(self.n)  # sum of their squares
        self._max = np.zeros(self.n)
        self._beyond = 0

    def command(self, t_s: float, values) -> None:
        """The command published at ``t_s`` (s), in force until the next one."""
        v = np.asarray(values, float).reshape(-1)
        if v.shape != (self.n,):
            raise ValueError(f"expected {self.n} tensions, got {v.size}")
        k = self._k
        if k:
            if np.array_equal(self._v[k - 1], v):
                return  # the same command again (held): the step function does not change
            t_s = max(float(t_s), self._t[k - 1])
        if k == self._t.size:
            k = self._compact(float(t_s))
        self._t[k], self._v[k] = t_s, v
        self._k = k + 1

    def _compact(self, now_s: float) -> int:
        """Drop commands older than the largest delay needs (keeping the one in force then); at least
        the older half."""
        k = self._k
        keep_from = int(np.searchsorted(self._t[:k], now_s - self.lags[-1] - 1.0, side="right")) - 1
        drop = max(keep_from, k // 2)
        self._t[: k - drop] = self._t[drop:k]
        self._v[: k - drop] = self._v[drop:k]
        self._k = k - drop
        return self._k

    def command_at(self, t_s) -> np.ndarray:
        """The command in force at ``t_s`` (s; scalar or array); before the first one, the first."""
        idx = np.searchsorted(self._t[: self._k], np.asarray(t_s, float), side="right") - 1
        return self._v[np.maximum(idx, 0)]

    def measure(self, t_s: float, values, out_of_bounds: bool = False) -> bool:
        """A measured sample at ``t_s`` (s, its stamp); False (not paired) before the first command.
        ``out_of_bounds``: it was beyond the bounds + margin (counted in the window)."""
        self._beyond += bool(out_of_bounds)
        if not self._k:
            self.unpaired += 1
            return False
        m = np.asarray(values, float).reshape(-1)
        r = m - self.command_at(float(t_s) - self.lags)
        self._s1 += r
        self._s2 += r * r
        self._m1 += m
        self._m2 += m * m
        np.maximum(self._max, np.abs(r[0]), out=self._max)
        self._count += 1
        return True

    def take(self) -> WindowStats:
        """This window's statistics; starts the next window (the command history stays)."""
        n = self._count
        if n:
            mean = self._s1[0] / n
            rms = np.sqrt(self._s2[0] / n)
        else:
            mean = rms = np.zeros(self.n)
        acc = self._lag
        for i, window in enumerate((self._s1, self._s2, self._m1, self._m2, n)):
            acc[i] = LAG_MEMORY * acc[i] + window
        s1, s2, m1, m2, w = acc
        lag = None
        if w > 0:
            cost = (s2 - s1 * s1 / w).sum(axis=1) / w  # residual variance per delay, N^2
            moved = (m2 - m1 * m1 / w).sum() / w  # variance of the measured tensions, N^2
            if moved > MIN_CONTRAST_N2 and cost.max() - cost.min() > MIN_CONTRAST_N2:
                lag = float(self.lags[int(np.argmin(cost))])
        stats = WindowStats(n, mean, rms, self._max.copy(), lag, self._beyond)
        self._clear()
        return stats
