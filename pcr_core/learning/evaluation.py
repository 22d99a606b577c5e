"""Evaluation of an inverse model against the physics.

Two target sets: the held-out test split of the training dataset, and fresh targets (fresh random
tensions solved by the physics; their platform positions become targets). For each:

- tension error: MSE (N^2, mean over targets and the robot's tensions) and RMSE as % of the tension
  range, against the tensions that generated the target;
- position error after re-simulation: the predicted tensions (already clipped to the bounds) are
  applied to ``robot.solve_batch``; the distance from the target is reported as mean, median, p95
  and max in mm and in % of the leg length (non-converged re-simulations are counted, excluded).

Timing as the paper (mean and std over 100 samples, same run): one physics solve from the rest
state per sample vs one single-query ANN inference; plus batch throughput.
"""

from __future__ import annotations

import os
import time

import numpy as np

from pcr_core.errors import PCRInputError
from pcr_core.machine import machine_info
from pcr_core.paper import paper_timing_record
from pcr_core.tension_vector import TENSION_NAMES, random_tensions, resimulate


def tension_errors(pred: np.ndarray, true: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict:
    err = np.asarray(pred, float) - np.asarray(true, float)
    mse = float(np.mean(err**2))
    rng = float(np.mean(np.asarray(hi, float) - np.asarray(lo, float)))
    return {
        "mse_n2": mse,
        "rmse_n": float(np.sqrt(mse)),
        "rmse_pct_range": float(100.0 * np.sqrt(mse) / rng),
        "mae_n": float(np.mean(np.abs(err))),
        "per_tendon_rmse_n": np.sqrt(np.mean(err**2, axis=0)).tolist(),
    }


def position_errors(targets: np.ndarray, achieved: np.ndarray, leg_length: float) -> dict:
    d = np.linalg.norm(np.asarray(achieved, float) - np.asarray(targets, float), axis=1)
    if d.size == 0:
        return {"n": 0}
    mm = d * 1e3
    pct = d / float(leg_length) * 100.0
    return {
        "n": int(d.size),
        "mean_mm": float(mm.mean()),
        "median_mm": float(np.median(mm)),
        "p95_mm": float(np.percentile(mm, 95)),
        "max_mm": float(mm.max()),
        "mean_pct_leg": float(pct.mean()),
        "median_pct_leg": float(np.median(pct)),
        "p95_pct_leg": float(np.percentile(pct, 95)),
        "max_pct_leg": float(pct.max()),
        "per_axis_rmse_mm": (
            np.sqrt(np.mean((np.asarray(achieved) - np.asarray(targets)) ** 2, axis=0)) * 1e3
        ).tolist(),
    }


def evaluate_targets(model, robot, targets: np.ndarray, true_tensions: np.ndarray) -> dict:
    """Predict, re-simulate and score one target set. Returns metrics + the arrays used for plots."""
    targets = np.asarray(targets, float)
    pred, info = model.predict(targets, return_info=True, outside="allow")
    achieved, conv = resimulate(robot, pred)
    lo, hi = model.tension_bounds
    inside = np.asarray(info["in_workspace"], bool)
    ok = conv
    out = {
        "n_targets": int(targets.shape[0]),
        "n_outside_workspace": int((~inside).sum()),
        "n_clipped": int(np.asarray(info["clipped"]).sum()),
        "n_resim_nonconverged": int((~conv).sum()),
        "tension": tension_errors(pred, true_tensions, lo, hi),
        "position": position_errors(targets[ok], achieved[ok], robot.leg_length),
        "position_inside_workspace": position_errors(
            targets[ok & inside], achieved[ok & inside], robot.leg_length
        ),
    }
    arrays = {
        "targets": targets,
        "achieved": achieved,
        "converged": conv,
        "pred": pred,
        "true": np.asarray(true_tensions, float),
        "inside": inside,
    }
    return out, arrays


def fresh_samples(robot, n: int, seed: int):
    """``n`` fresh random tensions (uniform in bounds, ``default_rng(seed)``) solved by the physics.

    Returns (tensions, positions) of the converged samples, and the count of non-converged ones.
    """
    if n < 1:
        raise PCRInputError(f"need >= 1 fresh sample, got {n}")
    t = random_tensions(robot, n, seed)
    pos, conv = resimulate(robot, t)
    return t[conv], pos[conv], int((~conv).sum())


def time_paper_style(model, robot, tensions: np.ndarray, targets: np.ndarray) -> dict:
    """Per sample: one physics solve from rest (``robot.solve``) and one ANN ``predict``; s.

    Uses the in-workspace targets only (the ANN call is the production fast path, which rejects
    targets outside the workspace).
    """
    inside = np.asarray(model.in_workspace(targets), bool)
    tensions, targets = np.asarray(tensions)[inside], np.asarray(targets)[inside]
    if targets.shape[0] == 0:
        raise PCRInputError("no in-workspace targets to time")
    phys, ann = [], []
    model.predict(targets[0])  # warm both (compiled code loaded, caches filled), then time
    robot.solve(tensions[0])
    for t, x in zip(tensions, targets):
        t0 = time.perf_counter()
        robot.solve(t)
        phys.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        model.predict(x)
        ann.append(time.perf_counter() - t0)
    phys, ann = np.asarray(phys), np.asarray(ann)
    return {
        "n_samples": int(phys.size),
        "physics_solve_mean_s": float(phys.mean()),
        "physics_solve_std_s": float(phys.std()),
        "ann_inference_mean_s": float(ann.mean()),
        "ann_inference_std_s": float(ann.std()),
        "speedup_mean": float(phys.mean() / ann.mean()),
        "paper": paper_timing_record(),
        "machine": machine_info(),
    }


def in_domain_targets(model, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) targets around the centre of the model's training domain (the middle 20% of its box)."""
    dom = model.domain
    rng = np.random.default_rng(seed)
    centre = 0.5 * (dom.lo + dom.hi)
    return centre + 0.2 * (dom.hi - dom.lo) * (rng.random((int(n), 3)) - 0.5)


def batch_throughput(model, n: int = 1_000_000, seed: int = 0, repeats: int = 3) -> dict:
    """Queries/s of ``predict`` on (n, 3) in-workspace targets (best of ``repeats``)."""
    x = in_domain_targets(model, n, seed)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.predict(x, outside="allow")
        best = min(best, time.perf_counter() - t0)
    return {"n": int(n), "best_time_s": float(best), "queries_per_s": float(n / best)}


def check_training_dataset(model, dataset) -> str:
    """Is ``dataset`` the one ``model`` was trained on? The bit-exact fingerprint, or else the same
    content up to ``CONTENT_ATOL`` (a solver change that moved results in the last bits). Returns
    how it matched; raises ``PCRInputError`` naming the differences otherwise."""
    from pcr_core.dataset_file import content_differences, content_summary

    dmeta = model.metadata.get("dataset", {})
    if dataset.fingerprint == dmeta.get("fingerprint"):
        return "fingerprint"
    why = "fingerprint differs"
    if dmeta.get("content"):
        diffs = content_differences(dmeta["content"], content_summary(dataset.arrays))
        if not diffs:
            return "content (fingerprint differs in the last bits)"
        why += "; " + "; ".join(diffs[:3])
    raise PCRInputError(
        f"dataset {dataset.path} is not the one this model was trained on ({why}); its test split is unknown"
    )


def evaluate_model(
    model,
    robot,
    dataset=None,
    n_fresh: int = 500,
    seed: int = 12345,
    timing_samples: int = 100,
    batch_n: int = 1_000_000,
    progress: bool = True,
):
    """Full evaluation. Returns (report dict, arrays dict for plots)."""
    from pcr_core.learning.split import split_indices
    from pcr_core.learning.training import training_rows

    model.check_robot(robot)
    shown = model.path
    if shown and os.path.abspath(shown).startswith(os.getcwd() + os.sep):
        shown = os.path.relpath(shown)  # no machine-specific prefix in committed reports
    report = {
        "model": {
            "path": shown,
            "architecture": model.architecture.describe(),
            "layer_sizes": list(model.architecture.layer_sizes),
            "paper_robot": tuple(robot.tension_names) == TENSION_NAMES,
            "robot_fingerprint": model.robot_fingerprint,
            "training": {
                k: model.metadata.get("metrics", {}).get(k)
                for k in ("best_val_mse_n2", "best_epoch", "val_mse_predict_mean_baseline_n2")
            },
        },
        "leg_length_m": float(robot.leg_length),
        "tension_bounds_n": [np.asarray(b).tolist() for b in model.tension_bounds],
    }
    arrays = {}
    steps = ["test split", "fresh targets", "timing"]
    from tqdm import tqdm

    bar = tqdm(steps, desc="pcr evaluate", disable=not progress, dynamic_ncols=True)
    for step in bar:
        bar.set_postfix_str(step)
        if step == "test split":
            if dataset is None:
                report["test_split"] = None
                continue
            report["test_split_dataset"] = check_training_dataset(model, dataset)
            rows = training_rows(dataset.arrays["converged"])
            sp = model.metadata["split"]
            split = split_indices(rows.size, sp["seed"], tuple(sp["fractions"]))
            test_rows = rows[split.test]
            res, arr = evaluate_targets(
                model, robot, dataset.arrays["positions"][test_rows], dataset.arrays["tensions"][test_rows]
            )
            report["test_split"] = res
            arrays["test"] = arr
            arrays["workspace_positions"] = dataset.arrays["positions"]
            arrays["workspace_converged"] = dataset.arrays["converged"]
        elif step == "fresh targets":
            t, p, n_bad = fresh_samples(robot, n_fresh, seed)
            res, arr = evaluate_targets(model, robot, p, t)
            res["n_fresh_nonconverged"] = n_bad
            res["seed"] = int(seed)
            report["fresh"] = res
            arrays["fresh"] = arr
        else:
            src = arrays["fresh"]
            keep = np.flatnonzero(src["inside"])[: int(timing_samples)]
            report["timing"] = time_paper_style(model, robot, src["true"][keep], src["targets"][keep])
            report["timing"]["batch"] = batch_throughput(model, batch_n)
    bar.close()
    report["history"] = model.metadata.get("training", {}).get("history")
    return report, arrays
