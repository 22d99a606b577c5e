"""``pcr bench ann``: ANN single-query latency and batch throughput vs a warm physics solve.

All numbers from the same process: the physics baseline is the ``accurate`` robot the model was
trained for, solving a slowly varying tension sequence with each solve warm-started from the
previous equilibrium (the best case for physics in a control loop).
"""
from __future__ import annotations

import os
import time

import numpy as np

TARGETS = {"single_query_us_max": 20.0, "speedup_vs_warm_physics_min": 100.0, "batch_queries_per_s_min": 1e6}


def single_query_latency(model, n: int = 20000, seed: int = 0) -> dict:
    """Per-call latency of ``model.predict(x)`` on (3,) in-workspace targets, in microseconds."""
    ws = model.workspace
    rng = np.random.default_rng(seed)
    centre = 0.5 * (ws.lo + ws.hi)
    xs = centre + 0.2 * (ws.hi - ws.lo) * (rng.random((256, 3)) - 0.5)
    xs = [x.copy() for x in xs]
    for x in xs:
        model.predict(x)
    per = []
    reps = max(1, int(n) // len(xs))
    for _ in range(reps):
        t0 = time.perf_counter()
        for x in xs:
            model.predict(x)
        per.append((time.perf_counter() - t0) / len(xs))
    per = np.asarray(per) * 1e6
    return {"n_calls": reps * len(xs), "mean_us": float(per.mean()), "median_us": float(np.median(per)),
            "min_us": float(per.min()), "p95_us": float(np.percentile(per, 95))}


def warm_physics(robot, n: int = 50, seed: int = 0) -> dict:
    """Warm-started ``robot.solve`` along a slowly varying tension path; seconds per solve."""
    lo, hi = (np.asarray(b, float) for b in robot.tension_bounds)
    rng = np.random.default_rng(seed)
    t = lo + (hi - lo) * (0.3 + 0.4 * rng.random(lo.shape[0]))
    step = 0.002 * (hi - lo)
    eq = robot.solve(t)
    times = []
    for k in range(int(n)):
        t = np.clip(t + step * rng.standard_normal(lo.shape[0]), lo, hi)
        t0 = time.perf_counter()
        eq = robot.solve(t, guess=eq)
        times.append(time.perf_counter() - t0)
    times = np.asarray(times)
    return {"n_solves": int(times.size), "mean_s": float(times.mean()), "median_s": float(np.median(times)),
            "std_s": float(times.std())}


def bench_ann(model, robot, n_single: int = 20000, n_batch: int = 1_000_000, n_physics: int = 50) -> dict:
    from pcr_core.learning.evaluation import batch_throughput

    single = single_query_latency(model, n_single)
    batch = batch_throughput(model, n_batch)
    phys = warm_physics(robot, n_physics)
    speedup = phys["median_s"] / (single["median_us"] * 1e-6)
    res = {
        "model": model.path,
        "single_query": single,
        "batch": batch,
        "warm_physics": phys,
        "speedup_vs_warm_physics": float(speedup),
        "targets": TARGETS,
        "load_average_1min": float(os.getloadavg()[0]),
        "cpu_count": os.cpu_count(),
    }
    res["pass"] = {
        "single_query": single["median_us"] <= TARGETS["single_query_us_max"],
        "speedup": speedup >= TARGETS["speedup_vs_warm_physics_min"],
        "batch": batch["queries_per_s"] >= TARGETS["batch_queries_per_s_min"],
    }
    return res


def format_table(res: dict) -> str:
    s, b, p = res["single_query"], res["batch"], res["warm_physics"]
    ok = res["pass"]

    def mark(flag):
        return "ok" if flag else "MISSED"

    rows = [
        ("ANN single query (median)", f"{s['median_us']:.2f} us", "<= 20 us", mark(ok["single_query"])),
        ("ANN single query (mean / p95)", f"{s['mean_us']:.2f} / {s['p95_us']:.2f} us", "", ""),
        ("warm accurate physics solve (median)", f"{p['median_s'] * 1e3:.3f} ms", "", ""),
        ("speed-up vs warm physics", f"{res['speedup_vs_warm_physics']:.0f}x", ">= 100x", mark(ok["speedup"])),
        (f"ANN batch ({b['n']:.0e} targets)", f"{b['queries_per_s']:.3g} /s", ">= 1e6 /s", mark(ok["batch"])),
    ]
    rows.append(("machine load (1-min average, cores)", f"{res['load_average_1min']:.2f} on {res['cpu_count']}",
                 "", ""))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    head = ("metric", "value", "target", "")
    w = [max(w[i], len(head[i])) for i in range(4)]
    line = lambda r: "  ".join(str(c).ljust(w[i]) for i, c in enumerate(r)).rstrip()  # noqa: E731
    return "\n".join([line(head), line(["-" * x for x in w])] + [line(r) for r in rows])
