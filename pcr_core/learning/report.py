"""JSON + markdown reports of an evaluation."""

from __future__ import annotations

import os
from pathlib import Path

from pcr_core.io import write_json
from pcr_core.machine import load_line
from pcr_core.paper import PAPER


def _fmt(v, nd=4):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def markdown_report(report: dict, plots: dict | None = None, rel_to=None) -> str:
    """Markdown summary; figure links are relative to directory ``rel_to`` (default: bare names). The
    paper's figures stand beside ours only for a model of the paper's robot (its nine tensions)."""
    m = report["model"]
    tr = m["training"]
    paper = m.get("paper_robot", True)

    def pp(text):
        return text if paper else "-"

    lines = [
        "# Inverse ANN evaluation",
        "",
        f"Model: `{m['path']}` ({m['architecture']}), robot fingerprint "
        f"`{str(m['robot_fingerprint'])[:16]}`.",
        "",
        "## Training (validation split)",
        "",
        "| quantity | ours | paper |",
        "|---|---|---|",
        f"| best validation MSE (N^2) | {_fmt(tr['best_val_mse_n2'])} | {pp(PAPER['val_mse_n2'])} |",
        f"| at epoch | {_fmt(tr['best_epoch'])} | {pp(PAPER['best_epoch'])} |",
        f"| predict-the-mean baseline MSE (N^2) | {_fmt(tr['val_mse_predict_mean_baseline_n2'])} | - |",
        "",
        "## Accuracy",
        "",
        "Tension error against the tensions that generated each target; position error after applying the "
        "ANN tensions (clipped to the bounds) to the physics and re-solving.",
        "",
        "| target set | n | tension MSE (N^2) | tension RMSE (% range) | pos. mean (mm) | median | p95 | max "
        "| mean (% leg) | p95 (% leg) | outside ws | re-sim failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, label in (("test_split", "test split"), ("fresh", "fresh targets")):
        r = report.get(key)
        if not r:
            continue
        t, p = r["tension"], r["position"]
        lines.append(
            f"| {label} | {r['n_targets']} | {_fmt(t['mse_n2'])} | {_fmt(t['rmse_pct_range'], 3)} | "
            f"{_fmt(p['mean_mm'], 3)} | {_fmt(p['median_mm'], 3)} | {_fmt(p['p95_mm'], 3)} | "
            f"{_fmt(p['max_mm'], 3)} | {_fmt(p['mean_pct_leg'], 3)} | {_fmt(p['p95_pct_leg'], 3)} | "
            f"{r['n_outside_workspace']} | {r['n_resim_nonconverged']} |"
        )
        q = r.get("position_inside_workspace")
        if q and q.get("n"):
            lines.append(
                f"| {label}, inside workspace only | {q['n']} | - | - | {_fmt(q['mean_mm'], 3)} | "
                f"{_fmt(q['median_mm'], 3)} | {_fmt(q['p95_mm'], 3)} | {_fmt(q['max_mm'], 3)} | "
                f"{_fmt(q['mean_pct_leg'], 3)} | {_fmt(q['p95_pct_leg'], 3)} | 0 | - |"
            )
    tm = report.get("timing")
    if tm:
        ps, pa = PAPER["sorosim_solve_s"], PAPER["ann_query_s"]
        paper_solve = pp(f"{ps['mean']:.3f} +- {ps['std']:.3f} (SoRoSim)")
        paper_query = pp(f"{pa['mean']:.3f} +- {pa['std']:.3f}")
        paper_speedup = pp(f"{PAPER['speedup']:.0f}x")
        lines += [
            "",
            f"## Timing (mean +- std over {tm['n_samples']} samples, same run)",
            "",
            "| | ours | paper |",
            "|---|---|---|",
            f"| physics solve from rest (s) | {tm['physics_solve_mean_s']:.4g} +- "
            f"{tm['physics_solve_std_s']:.2g} "
            f"| {paper_solve} |",
            f"| ANN single query (s) | {tm['ann_inference_mean_s']:.3g} +- {tm['ann_inference_std_s']:.2g} "
            f"| {paper_query} |",
            f"| speed-up | {tm['speedup_mean']:.0f}x | {paper_speedup} |",
            f"| ANN batch throughput (queries/s) | {tm['batch']['queries_per_s']:.3g} | - |",
        ]
        if tm.get("machine"):
            lines += ["", load_line(tm["machine"]) + "; timings move 2-3x with load."]
    if plots:
        lines += ["", "## Figures", ""]
        for name, p in plots.items():
            rel = (
                Path(p).name
                if rel_to is None
                else Path(os.path.relpath(Path(p).resolve(), Path(rel_to).resolve()))
            )
            lines.append(f"![{name}]({rel})")
    return "\n".join(lines) + "\n"


def write_reports(report: dict, plots: dict, out_dir) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    full = dict(report)
    full["plots"] = plots
    write_json(out / "report.json", full)
    (out / "report.md").write_text(markdown_report(report, plots, rel_to=out))
    return {"json": str(out / "report.json"), "markdown": str(out / "report.md")}
