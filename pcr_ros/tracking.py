"""Tracking error bookkeeping (RMS, max, per cycle; latest-setpoint and stamp-paired) and the
end-of-run CSV and PNG.

Two errors per measurement: ``error`` against the *latest* setpoint (what a user sees, the loop's lag
included) and ``model_error`` against the setpoint whose stamp the measurement carries (the setpoint
that produced it: the inverse's own error, independent of scheduling); ``latency`` = receive time -
that stamp. Unpaired measurements (no known stamp) have NaN there and are left out of the paired
statistics. Statistics without samples are absent, never NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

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


class TrackingLog:
    """Samples (time s, cycle, target (3,), measured (3,), paired target (3,) or None, latency s or None)."""

    def __init__(self):
        self._rows = []

    def add(
        self,
        t: float,
        cycle: int,
        target: np.ndarray,
        measured: np.ndarray,
        paired=None,
        latency_s: float | None = None,
    ) -> float:
        err = float(np.linalg.norm(measured - target))
        model = float(np.linalg.norm(measured - paired)) if paired is not None else np.nan
        lat = latency_s * 1e3 if latency_s is not None else np.nan
        self._rows.append((t, cycle, *target, *measured, err, model, lat))
        return err

    def __len__(self):
        return len(self._rows)

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self._rows, float).reshape(-1, len(COLUMNS))

    @staticmethod
    def _errors(e: np.ndarray, prefix: str = "") -> dict:
        if not e.size:
            return {}
        return {f"{prefix}rms_m": float(np.sqrt(np.mean(e**2))), f"{prefix}max_m": float(e.max())}

    def summary(self) -> dict:
        """samples, paired, rms_m/max_m, model_rms_m/model_max_m, latency_ms_p50/p99 (those with
        samples only) and per-cycle entries."""
        a = self.array
        e, m, lat = a[:, 8], a[:, 9], a[:, 10]
        paired = np.isfinite(m)
        out = dict(samples=int(len(a)), paired=int(paired.sum()))
        out.update(self._errors(e))
        out.update(self._errors(m[paired], "model_"))
        if paired.any():
            out.update(
                latency_ms_p50=float(np.percentile(lat[paired], 50)),
                latency_ms_p99=float(np.percentile(lat[paired], 99)),
            )
        cycles = []
        for c in np.unique(a[:, 1]).astype(int):
            sel = a[:, 1] == c
            entry = dict(cycle=int(c), samples=int(sel.sum()))
            entry.update(self._errors(e[sel]))
            entry.update(self._errors(m[sel & paired], "model_"))
            cycles.append(entry)
        out["cycles"] = cycles
        return out

    def write_csv(self, file) -> Path:
        p = Path(file)
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(p, self.array, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
        return p

    def write_plot(self, file, title: str = "") -> Path:
        """The tracking figure (top view, z, error, per-axis error: pcr_ros.recording.plot_run)."""
        from pcr_ros.recording import RunSamples, plot_run

        a = self.array
        paired = a[:, COLUMNS.index("model_error_m")]
        return plot_run(
            RunSamples(
                a[:, 0] - a[0, 0], a[:, 2:5], a[:, 5:8], paired if np.isfinite(paired).any() else None
            ),
            file,
            title,
        )
