"""Benchmark of the inverse statics: physics, ANN and ANN+refine on the same fresh targets.

Targets are drawn uniformly inside the reachable workspace (hull shrunk by 0.5 mm; seeded) and kept
where the physics inverse confirms them reachable (the hull slightly overestimates the set). For every
method the tensions are re-simulated with the forward statics and the distance of the platform from
the target is reported (the number that matters to a user), with the query time. A tracking run
(a circle, each query warm-started from the previous result) gives the control-loop latency, with
the warm forward solves of the same tension steps timed interleaved with the queries (the goal: a warm
inverse query at most 1.5x a warm forward solve).
"""

from __future__ import annotations

import time

import numpy as np

from pcr_core.bench.common import timing_stats
from pcr_core.machine import load_line, machine_info
from pcr_core.tension_vector import resimulated_error

TARGETS = {
    "physics_error_mm": 0.01,
    "physics_warm_median_ms": 2.0,
    "physics_cold_median_ms": 20.0,
    "wellposed_ann_median_mm": 0.3,
    "wellposed_ann_p95_mm": 1.0,
}


def _stats(values, scale=1.0) -> dict:
    return timing_stats(values, scale, "", ("mean", "median", "p95", "max"))


def fresh_targets(robot, workspace, n: int, seed: int, margin: float = 5e-4) -> np.ndarray:
    """n seeded targets (n, 3) uniform in the workspace hull shrunk by ``margin`` (m)."""
    return workspace.sample(n, np.random.default_rng(seed), margin=-margin)


def run(robot, models=(), n: int = 50, seed: int = 0, track_points: int = 200, laps: int = 5) -> dict:
    from pcr_core.workspace import ReachableWorkspace

    ws = ReachableWorkspace.load_or_compute(robot)
    targets = fresh_targets(robot, ws, n, seed)
    robot.inverse(targets[0])  # JIT warm-up
    out = {"n_targets": int(n), "seed": int(seed), "targets": TARGETS, "methods": {}}

    def record(name, tensions, times, extra=None):
        err = resimulated_error(robot, targets, np.asarray(tensions))
        out["methods"][name] = {
            "error_mm": _stats(err, 1e3),
            "time_ms": _stats(times, 1e3),
            "within_0.01mm": float(np.mean(err <= 1e-5)),
            **(extra or {}),
        }

    res, times = [], []
    for p in targets:
        t0 = time.perf_counter()
        res.append(robot.inverse(p))
        times.append(time.perf_counter() - t0)
    # the convex hull slightly overestimates the reachable set: keep the targets the physics
    # confirms reachable (the others are counted and reported)
    keep = np.array([r.reachable for r in res])
    out["n_unreachable_excluded"] = int((~keep).sum())
    targets, res, times = targets[keep], [r for r, k in zip(res, keep) if k], list(np.asarray(times)[keep])
    out["n_targets"] = int(keep.sum())
    record(
        "physics (cold)",
        [r.tensions for r in res],
        times,
        {"iterations_median": float(np.median([r.iterations for r in res]))},
    )

    for path in models:
        from pcr_core.learning.model import InverseModel

        model = InverseModel.load(path, robot=robot)
        mode = _dataset_mode(model)
        n_data = model.metadata.get("dataset", {}).get("n_samples", "?")
        label = f"ann [{mode} data, n={n_data}: {model.architecture.describe()}]"
        pred, t_ann = [], []
        for p in targets:
            t0 = time.perf_counter()
            pred.append(model.predict(p, outside="allow"))
            t_ann.append(time.perf_counter() - t0)
        record(label, pred, t_ann)
        ref, t_ref = [], []
        for p, g in zip(targets, pred):
            t0 = time.perf_counter()
            ref.append(robot.inverse(p, guess=g).tensions)
            t_ref.append(time.perf_counter() - t0)
        record(label.replace("ann [", "ann+refine [", 1), ref, t_ref)

    # tracking: a circle through the middle of the workspace, warm-started query after query
    lo, hi = ws.bounds
    centre = np.array([0.0, 0.0, 0.5 * (lo[2] + hi[2])])
    radius = 0.25 * min(hi[0] - lo[0], hi[1] - lo[1])
    th = np.linspace(0.0, 2.0 * np.pi, track_points, endpoint=False)
    path = centre + radius * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)
    # each query is followed by the warm forward solve (predictor) of the same tension step, as a
    # simulator would run it: the two are timed interleaved, so the machine's drifts reach both alike
    prev = robot.inverse(path[0])
    eq, t_track, e_track, it_track, t_fwd = robot.solve(prev.tensions), [], [], [], []
    for p in np.concatenate([path[1:]] + [path] * (int(laps) - 1)):
        t0 = time.perf_counter()
        prev = robot.inverse(p, guess=prev)
        t_track.append(time.perf_counter() - t0)
        e_track.append(prev.error)
        it_track.append(prev.iterations)
        t0 = time.perf_counter()
        eq = robot.solve(prev.tensions, guess=eq)
        t_fwd.append(time.perf_counter() - t0)
    step = float(np.linalg.norm(path[1] - path[0]))
    out["tracking"] = {
        "radius_mm": radius * 1e3,
        "centre_mm": (centre * 1e3).tolist(),
        "points": int(track_points),
        "laps": int(laps),
        "step_mm": step * 1e3,
        "time_ms": _stats(t_track, 1e3),
        "error_mm": _stats(e_track, 1e3),
        "iterations_mean": float(np.mean(it_track)),
        "forward_warm_time_ms": _stats(t_fwd, 1e3),
        "ratio_inverse_to_forward": float(np.median(t_track) / np.median(t_fwd)),
    }
    phys = out["methods"]["physics (cold)"]
    checks = {
        "physics error <= 0.01 mm (max)": (phys["error_mm"]["max"], TARGETS["physics_error_mm"]),
        "physics warm (tracking) median <= 2 ms": (
            out["tracking"]["time_ms"]["median"],
            TARGETS["physics_warm_median_ms"],
        ),
        "physics cold median <= 20 ms": (phys["time_ms"]["median"], TARGETS["physics_cold_median_ms"]),
    }
    for name, m in out["methods"].items():
        if name.startswith("ann+refine"):
            checks[f"{name} error <= 0.01 mm (max)"] = (m["error_mm"]["max"], TARGETS["physics_error_mm"])
        elif name.startswith("ann [inverse"):
            checks[f"{name} median <= 0.3 mm"] = (m["error_mm"]["median"], TARGETS["wellposed_ann_median_mm"])
            checks[f"{name} p95 <= 1 mm"] = (m["error_mm"]["p95"], TARGETS["wellposed_ann_p95_mm"])
    checks["warm inverse / warm forward (same run) <= 1.5"] = (
        out["tracking"]["ratio_inverse_to_forward"],
        1.5,
    )
    out["checks"] = {k: {"value": v, "target": t, "pass": bool(v <= t)} for k, (v, t) in checks.items()}
    out["machine"] = machine_info()
    return out


def table(result: dict) -> str:
    lines = [
        f"Inverse statics on {result['n_targets']} fresh reachable workspace targets (seed {result['seed']}; "
        f"{result['n_unreachable_excluded']} drawn targets the physics found unreachable excluded); "
        "errors after re-simulating the tensions",
        "",
        "| method | error median (mm) | p95 | max | within 0.01 mm | time median (ms) | p95 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in result["methods"].items():
        e, t = m["error_mm"], m["time_ms"]
        lines.append(
            f"| {name} | {e['median']:.2e} | {e['p95']:.2e} | {e['max']:.2e} | "
            f"{100 * m['within_0.01mm']:.0f}% | {t['median']:.3f} | {t['p95']:.3f} |"
        )
    tr = result["tracking"]
    lines += [
        "",
        f"Tracking a {tr['radius_mm']:.1f} mm circle ({tr['points']} points x {tr.get('laps', 1)} laps, "
        f"{tr['step_mm']:.2f} mm steps, warm-started): median {tr['time_ms']['median']:.3f} ms, "
        f"p95 {tr['time_ms']['p95']:.3f} ms, {tr['iterations_mean']:.2f} iterations, "
        f"max error {tr['error_mm']['max']:.1e} mm; warm forward solves of the same steps (interleaved): "
        f"median {tr['forward_warm_time_ms']['median']:.3f} ms; ratio "
        f"{tr['ratio_inverse_to_forward']:.2f}x",
        "",
    ]
    for k, c in result["checks"].items():
        lines.append(f"  [{'PASS' if c['pass'] else 'FAIL'}] {k}: {c['value']:.4g}")
    lines.append(load_line(result.get("machine")))
    return "\n".join(lines)


def _dataset_mode(model) -> str:
    """'paper' or 'inverse': the mode of the dataset the model was trained on."""
    ds = model.metadata.get("dataset", {})
    for rec in (ds, ds.get("spec", {}), ds.get("manifest", {}).get("spec", {})):
        if isinstance(rec, dict) and rec.get("mode"):
            return str(rec["mode"])
    return "paper"
