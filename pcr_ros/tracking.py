"""Tracking error bookkeeping (RMS, max, per cycle) and the end-of-run CSV and PNG."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


class TrackingLog:
    """Samples (time s, cycle, target (3,), measured (3,)); errors are Euclidean norms in m."""

    def __init__(self):
        self._rows = []

    def add(self, t: float, cycle: int, target: np.ndarray, measured: np.ndarray) -> float:
        err = float(np.linalg.norm(measured - target))
        self._rows.append((t, cycle, *target, *measured, err))
        return err

    def __len__(self):
        return len(self._rows)

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self._rows, float).reshape(-1, 9)

    def summary(self) -> dict:
        a = self.array
        if not len(a):
            return dict(samples=0, rms_m=math.nan, max_m=math.nan, cycles=[])
        e = a[:, 8]
        cycles = []
        for c in np.unique(a[:, 1]).astype(int):
            ec = e[a[:, 1] == c]
            cycles.append(dict(cycle=int(c), samples=int(ec.size), rms_m=float(np.sqrt(np.mean(ec ** 2))),
                               max_m=float(ec.max())))
        return dict(samples=int(e.size), rms_m=float(np.sqrt(np.mean(e ** 2))), max_m=float(e.max()),
                    cycles=cycles)

    def write_csv(self, file) -> Path:
        p = Path(file)
        p.parent.mkdir(parents=True, exist_ok=True)
        header = "time_s,cycle,target_x_m,target_y_m,target_z_m,measured_x_m,measured_y_m,measured_z_m,error_m"
        np.savetxt(p, self.array, delimiter=",", header=header, comments="", fmt="%.9g")
        return p

    def write_plot(self, file, title: str = "") -> Path:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        p = Path(file)
        p.parent.mkdir(parents=True, exist_ok=True)
        a = self.array
        s = self.summary()
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.8))
        ax1.plot(a[:, 2] * 1e3, a[:, 3] * 1e3, "k--", lw=1, label="target")
        ax1.plot(a[:, 5] * 1e3, a[:, 6] * 1e3, "C0", lw=1, label="achieved (simulated)")
        ax1.set(xlabel="x [mm]", ylabel="y [mm]", title="platform path (base frame, top view)")
        ax1.axis("equal")
        ax1.legend(loc="upper right", fontsize=8)
        ax2.plot(a[:, 0], a[:, 8] * 1e3, "C3", lw=1)
        ax2.set(xlabel="time [s]", ylabel="tracking error [mm]",
                title=f"RMS {s['rms_m'] * 1e3:.3f} mm, max {s['max_m'] * 1e3:.3f} mm")
        ax2.grid(alpha=0.3)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(p, dpi=120)
        plt.close(fig)
        return p
