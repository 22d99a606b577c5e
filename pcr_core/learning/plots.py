"""PNG figures of training and evaluation (matplotlib, Agg backend). Units: mm, N, N^2."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcr_core.figures import pyplot, save_figure
from pcr_core.paper import PAPER


def loss_curves(
    history: dict,
    best_epoch: int,
    path,
    paper=(PAPER["best_epoch"], PAPER["val_mse_n2"]),
    sizes: str = "3-40-30-20-9-9",
    n_tensions: int = 9,
) -> Path:
    """Training and validation MSE (N^2) vs epoch, best epoch marked (the paper's Fig. 5); ``paper``
    (epoch, MSE) or None; ``sizes``: the layer widths in the title; ``n_tensions``: the outputs."""
    plt = pyplot()
    tr = np.asarray(history["train_mse_n2"])
    va = np.asarray(history["val_mse_n2"])
    ep = np.arange(1, tr.size + 1)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    ax.plot(ep, tr, label="training MSE")
    ax.plot(ep, va, label="validation MSE")
    if best_epoch:
        ax.axvline(best_epoch, color="k", ls="--", lw=0.8)
        ax.plot(
            [best_epoch],
            [va[best_epoch - 1]],
            "ko",
            label=f"best: {va[best_epoch - 1]:.4g} N$^2$ @ epoch {best_epoch}",
        )
    if paper:
        ax.plot([paper[0]], [paper[1]], "r*", ms=10, label=f"paper: {paper[1]} @ epoch {paper[0]}")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    what = "nine tensions" if n_tensions == 9 else f"{n_tensions} tensions"
    ax.set_ylabel(f"MSE of the {what} (N$^2$)")
    ax.set_title(f"Training of the inverse ANN ({sizes})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def predicted_vs_simulated(targets: np.ndarray, achieved: np.ndarray, path, title: str) -> Path:
    """Target vs re-simulated platform position per axis, with y = x (the paper's Fig. 6)."""
    plt = pyplot()
    t = np.asarray(targets) * 1e3
    a = np.asarray(achieved) * 1e3
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), dpi=100)
    for i, (ax, name) in enumerate(zip(axes, "xyz")):
        ax.scatter(t[:, i], a[:, i], s=6, alpha=0.6)
        lo = min(t[:, i].min(), a[:, i].min())
        hi = max(t[:, i].max(), a[:, i].max())
        ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="y = x")
        rmse = np.sqrt(np.mean((a[:, i] - t[:, i]) ** 2))
        ax.set_title(f"{name}: RMSE {rmse:.3g} mm")
        ax.set_xlabel(f"target {name} (mm, simulated)")
        ax.set_ylabel(f"{name} reached with ANN tensions (mm)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left")
    fig.suptitle(title)
    return save_figure(fig, path)


def tensions_pred_vs_true(pred: np.ndarray, true: np.ndarray, path, title: str) -> Path:
    """Predicted vs generating tension, all tendons pooled (shows the ill-posedness)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5), dpi=100)
    ax.scatter(np.asarray(true).ravel(), np.asarray(pred).ravel(), s=3, alpha=0.3)
    lo = float(min(np.min(true), np.min(pred)))
    hi = float(max(np.max(true), np.max(pred)))
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="y = x")
    rmse = np.sqrt(np.mean((np.asarray(pred) - np.asarray(true)) ** 2))
    ax.set_title(f"{title}\nRMSE {rmse:.3g} N")
    ax.set_xlabel("tension that generated the target (N)")
    ax.set_ylabel("ANN tension (N)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left")
    return save_figure(fig, path)


def workspace_3d(positions: np.ndarray, converged: np.ndarray, path) -> Path:
    """Sampled platform positions in 3-D (the paper's Fig. 3), mm; non-converged in red."""
    plt = pyplot()
    p = np.asarray(positions) * 1e3
    c = np.asarray(converged, bool)
    fig = plt.figure(figsize=(7.5, 6.5), dpi=100)
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(p[c, 0], p[c, 1], p[c, 2], c=p[c, 2], s=4, cmap="viridis", alpha=0.8)
    if (~c).any():
        ax.scatter(p[~c, 0], p[~c, 1], p[~c, 2], c="r", s=10, label=f"non-converged ({int((~c).sum())})")
        ax.legend()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)", labelpad=10)
    ax.set_title(f"Workspace sampled by random tensions ({int(c.sum())} samples)")
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.12, label="z (mm)")
    return save_figure(fig, path)


def error_histogram(errors_mm: dict, path) -> Path:
    """Histogram of position errors after re-simulation (mm), one series per target set."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=100)
    for name, e in errors_mm.items():
        ax.hist(np.asarray(e), bins=40, alpha=0.55, label=f"{name} (median {np.median(e):.3g} mm)")
    ax.set_xlabel("distance from target after re-simulation (mm)")
    ax.set_ylabel("targets")
    ax.set_title("Position error of the ANN tensions")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def evaluation_plots(report: dict, arrays: dict, out_dir) -> dict:
    """All figures for an evaluation; returns {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    hist = report.get("history")
    if hist:
        m = report["model"]
        sizes = m.get("layer_sizes")
        kw = {} if not sizes or m.get("paper_robot", True) else {"paper": None}
        if sizes:
            kw.update(sizes="-".join(map(str, sizes)), n_tensions=int(sizes[-1]))
        paths["loss_curves"] = loss_curves(hist, m["training"]["best_epoch"], out / "loss_curves.png", **kw)
    errs = {}
    for key, label in (("test", "test split"), ("fresh", "fresh targets")):
        if key in arrays:
            a = arrays[key]
            ok = a["converged"]
            paths[f"{key}_positions"] = predicted_vs_simulated(
                a["targets"][ok],
                a["achieved"][ok],
                out / f"{key}_positions.png",
                f"Target vs position reached with ANN tensions ({label}, re-simulated)",
            )
            paths[f"{key}_tensions"] = tensions_pred_vs_true(
                a["pred"], a["true"], out / f"{key}_tensions.png", f"ANN vs generating tensions ({label})"
            )
            errs[label] = np.linalg.norm(a["achieved"][ok] - a["targets"][ok], axis=1) * 1e3
    if errs:
        paths["position_error_hist"] = error_histogram(errs, out / "position_error_hist.png")
    if "workspace_positions" in arrays:
        paths["workspace"] = workspace_3d(
            arrays["workspace_positions"], arrays["workspace_converged"], out / "workspace.png"
        )
    return {k: str(v) for k, v in paths.items()}
