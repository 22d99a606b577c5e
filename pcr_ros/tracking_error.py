"""Tracking-error statistics of a run in bounded time and memory, and its samples streamed to a CSV.

Two errors per measurement: ``error`` against the *latest* setpoint (what a user sees, the loop's lag
included) and ``model_error`` against the setpoint whose stamp the measurement carries (the setpoint
that produced it: the inverse's own error, independent of scheduling); ``latency`` = receive time -
that stamp. A third, ``path`` error (:meth:`TrackingLog.add_path`), compares a measurement with the
path at the instant it shows (its command's stamp plus the time that command had acted): a platform
that moves smoothly between two held setpoints is not charged for the hold. Unpaired measurements
(no known stamp) have NaN there and are left out of the paired statistics. Statistics without samples
are absent, never NaN.

Every statistic is streaming, O(1) per sample and in memory: RMS and max from running sums
(:class:`ErrorStats`), latency percentiles from a fixed log-spaced histogram (:class:`LatencyHistogram`,
1 % bins), per cycle and overall. The samples themselves are not kept: :class:`TrackingLog` writes each
one as a CSV row to a spool file as it comes; the end-of-run CSV is that file moved into place, and the
PNG is drawn from it (``pcr_ros.recording``, as ``pcr plot-run`` does).
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np

from pcr_ros.trajectories import orientation_error

COLUMNS = (
    "time_s",
    "cycle",
    "target_x_m",
    "target_y_m",
    "target_z_m",
    "measured_x_m",
    "measured_y_m",
    "measured_z_m",
    "error_m",
    "model_error_m",
    "latency_ms",
)
#: Write buffer of the sample spool, bytes (a few hundred rows: one write call per buffer).
SPOOL_BUFFER = 1 << 16


class ErrorStats:
    """Running count, RMS and max of a series of error magnitudes (O(1) per sample)."""

    __slots__ = ("n", "sum_sq", "max")

    def __init__(self):
        self.n = 0
        self.sum_sq = 0.0
        self.max = -math.inf

    def add(self, e: float) -> None:
        self.n += 1
        self.sum_sq += e * e
        if e > self.max:
            self.max = e

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.n) if self.n else math.nan

    def as_dict(self, prefix: str = "", unit: str = "m") -> dict:
        """``{prefix}rms_{unit}`` and ``{prefix}max_{unit}``; empty without samples (never NaN)."""
        if not self.n:
            return {}
        return {f"{prefix}rms_{unit}": self.rms, f"{prefix}max_{unit}": self.max}


class LatencyHistogram:
    """Latencies (ms) in fixed log-spaced bins of ``ratio`` (1 %) from ``lo`` to ``hi`` ms: percentiles
    in O(bins) whatever the number of samples, within half a bin (0.5 %) of the exact order statistics
    (values below ``lo`` share the first bin, above ``hi`` the last; the estimate is clipped to the exact
    min and max)."""

    __slots__ = ("_counts", "_lo", "_inv_log_r", "_r", "n", "min", "max")

    def __init__(self, lo: float = 1e-3, hi: float = 1e6, ratio: float = 1.01):
        self._lo, self._r = float(lo), float(ratio)
        self._inv_log_r = 1.0 / math.log(ratio)
        self._counts = np.zeros(int(math.ceil(math.log(hi / lo) * self._inv_log_r)) + 1, np.int64)
        self.n = 0
        self.min, self.max = math.inf, -math.inf

    def add(self, ms: float) -> None:
        i = int(math.log(ms / self._lo) * self._inv_log_r) if ms > self._lo else 0
        self._counts[min(i, len(self._counts) - 1)] += 1
        self.n += 1
        self.min, self.max = min(self.min, ms), max(self.max, ms)

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0-100), numpy's linear interpolation between the estimated order
        statistics; NaN without samples."""
        if not self.n:
            return math.nan
        h = (self.n - 1) * q / 100.0
        k = min(int(h), self.n - 1)
        ranks = (k, min(k + 1, self.n - 1))
        bins = np.searchsorted(np.cumsum(self._counts), [r + 1 for r in ranks])
        a, b = (self._order_statistic(r, int(i)) for r, i in zip(ranks, bins))
        return float(min(max(a + (h - k) * (b - a), self.min), self.max))

    def _order_statistic(self, rank: int, b: int) -> float:
        """Estimate of the ``rank``-th smallest sample, which lies in bin ``b``: the exact min / max at
        the ends, else the bin's geometric centre."""
        if rank == 0:
            return self.min
        if rank == self.n - 1:
            return self.max
        return self._lo * self._r ** (b + 0.5)


class TrackingLog:
    """The run's position-tracking statistics (overall and per cycle; latest-setpoint and stamp-paired)
    and, once :meth:`open_spool` was called, every sample as a CSV row (``COLUMNS``) in that file.

    Memory: a few numbers per cycle and a 2k-bin histogram, whatever the number of samples."""

    def __init__(self, spool=None):
        self.error = ErrorStats()
        self.model = ErrorStats()
        self.path_error = ErrorStats()
        self.latency = LatencyHistogram()
        self._cycles: dict[int, tuple[ErrorStats, ErrorStats]] = {}
        self._file = None  # the open spool
        self.path: Path | None = None  # where the samples are (spool, then the written CSV)
        if spool is not None:
            self.open_spool(spool)

    # ----------------------------------------------------------------------------- samples
    def open_spool(self, path) -> Path:
        """Stream the samples from now on to ``path`` (created, with its folder; OSError if it cannot be)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        self._file = p.open("w", buffering=SPOOL_BUFFER)
        self._file.write(",".join(COLUMNS) + "\n")
        self.path = p
        return p

    @property
    def spooling(self) -> bool:
        return self._file is not None

    def add(
        self,
        t: float,
        cycle: int,
        target: np.ndarray,
        measured: np.ndarray,
        paired=None,
        latency_s: float | None = None,
    ) -> float:
        """One measurement (time s, cycle, latest setpoint (3,) m, measured (3,) m, the stamp-paired
        setpoint (3,) m or None, latency s or None); returns the error vs the latest setpoint, m."""
        tx, ty, tz = float(target[0]), float(target[1]), float(target[2])
        mx, my, mz = float(measured[0]), float(measured[1]), float(measured[2])
        err = math.sqrt((mx - tx) ** 2 + (my - ty) ** 2 + (mz - tz) ** 2)
        self.error.add(err)
        cyc = self._cycles.get(cycle)
        if cyc is None:
            cyc = self._cycles[cycle] = (ErrorStats(), ErrorStats())
        cyc[0].add(err)
        model = lat = math.nan
        if paired is not None:
            model = math.sqrt((mx - paired[0]) ** 2 + (my - paired[1]) ** 2 + (mz - paired[2]) ** 2)
            self.model.add(model)
            cyc[1].add(model)
            if latency_s is not None:
                lat = latency_s * 1e3
                self.latency.add(lat)
        if self._file is not None:
            self._file.write(
                f"{t:.9g},{cycle},{tx:.9g},{ty:.9g},{tz:.9g},{mx:.9g},{my:.9g},{mz:.9g},"
                f"{err:.9g},{model:.9g},{lat:.9g}\n"
            )
        return err

    def add_path(self, error: np.ndarray) -> float:
        """One measurement minus the path at the instant it shows, (3,) m; returns its norm, m."""
        e = math.sqrt(float(error[0]) ** 2 + float(error[1]) ** 2 + float(error[2]) ** 2)
        self.path_error.add(e)
        return e

    def __len__(self):
        return self.error.n

    # -------------------------------------------------------------------------- statistics
    def summary(self, cycles: bool = True) -> dict:
        """samples, paired, rms_m/max_m, model_rms_m/model_max_m, path_samples, path_rms_m/path_max_m,
        latency_ms_p50/p99 (those with samples only) and, with ``cycles``, per-cycle entries (``cycles``:
        the only part that grows, by one entry per cycle)."""
        out = dict(samples=self.error.n, paired=self.model.n)
        out.update(self.error.as_dict())
        out.update(self.model.as_dict("model_"))
        if self.path_error.n:
            out.update(path_samples=self.path_error.n, **self.path_error.as_dict("path_"))
        if self.latency.n:
            out.update(latency_ms_p50=self.latency.percentile(50), latency_ms_p99=self.latency.percentile(99))
        if cycles:
            out["cycles"] = [
                dict(cycle=c, samples=e.n, **e.as_dict(), **m.as_dict("model_"))
                for c, (e, m) in sorted(self._cycles.items())
            ]
        return out

    def cycle(self, c: int) -> dict | None:
        """One cycle's entry (as in ``summary()['cycles']``), None if it has no sample."""
        if c not in self._cycles:
            return None
        e, m = self._cycles[c]
        return dict(cycle=c, samples=e.n, **e.as_dict(), **m.as_dict("model_"))

    # ----------------------------------------------------------------------------- outputs
    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        """Finish the spool (the samples stay at ``path``); no more rows are written."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def write_csv(self, file) -> Path:
        """Move the samples file to ``file`` (its folder created); they are then read from there."""
        if self.path is None:
            raise OSError("no samples file: the spool was never opened")
        self.close()
        p = Path(file)
        if p.resolve() != self.path.resolve():
            p.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.replace(self.path, p)
            except OSError:  # another file system
                shutil.move(str(self.path), str(p))
            self.path = p
        return p

    def discard(self) -> None:
        """Close and delete the samples file (a spool that no output asked to keep)."""
        self.close()
        if self.path is not None:
            self.path.unlink(missing_ok=True)
            self.path = None

    def write_plot(self, file, title: str = "") -> Path:
        """The tracking figure (top view, z, error, per-axis error: pcr_ros.recording.plot_run), drawn
        from the samples file."""
        from pcr_ros.recording import plot_run, samples_from_csv

        self.flush()
        if self.path is None:
            raise OSError("no samples file: the spool was never opened")
        run = samples_from_csv(self.path)
        if run.model_error is not None and not np.isfinite(run.model_error).any():
            run.model_error = None
        return plot_run(run, file, title)


class OrientationStats:
    """Orientation errors (deg, the angle of R_target^T R) of measured poses, streaming: against the
    latest setpoint and against the stamp-paired one (only when paired)."""

    def __init__(self):
        self.latest = ErrorStats()
        self.paired = ErrorStats()

    def add(self, R_latest: np.ndarray, R_measured: np.ndarray, R_paired=None) -> float:
        """One measured rotation; returns its error vs the latest setpoint, deg."""
        e = math.degrees(float(orientation_error(R_latest, R_measured)))
        self.latest.add(e)
        if R_paired is not None:
            self.paired.add(math.degrees(float(orientation_error(R_paired, R_measured))))
        return e

    def __len__(self):
        return self.latest.n

    def summary(self) -> dict:
        """orientation_samples, orientation_rms_deg / _max_deg (latest setpoint), orientation_model_rms_deg /
        _max_deg (stamp-paired), those with samples only."""
        return {
            "orientation_samples": self.latest.n,
            **self.latest.as_dict("orientation_", "deg"),
            **self.paired.as_dict("orientation_model_", "deg"),
        }
