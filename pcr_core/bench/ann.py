"""``pcr bench ann``: ANN single-query latency and batch throughput vs a warm physics solve.

All numbers from the same process: the physics baseline is the robot the model was trained for (the
shipped model's: the ``accurate`` preset; ``pcr bench ann --model DIR --robot FILE`` for any robot's
model), solving a slowly varying tension sequence with each solve warm-started from the previous
equilibrium (the best case for physics in a control loop).
"""

from __future__ import annotations

import time

import numpy as np

from pcr_core.bench.common import check, format_rows, timing_stats
from pcr_core.machine import load_line, machine_info

TARGETS = {"single_query_us_max": 20.0, "speedup_vs_warm_physics_min": 100.0, "batch_queries_per_s_min": 1e6}


def single_query_latency(model, n: int = 20000, seed: int = 0) -> dict:
    """Per-call latency of ``model.predict(x)`` on (3,) in-domain targets, in microseconds."""
    from pcr_core.learning.evaluation import in_domain_targets

    xs = [x.copy() for x in in_domain_targets(model, 256, seed)]
    for x in xs:
        model.predict(x)
    per = []
    reps = max(1, int(n) // len(xs))
    for _ in range(reps):
        t0 = time.perf_counter()
        for x in xs:
            model.predict(x)
        per.append((time.perf_counter() - t0) / len(xs))
    return {"n_calls": reps * len(xs), **timing_stats(per, 1e6, "us", keys=("mean", "median", "min", "p95"))}


def warm_physics(robot, n: int = 50, seed: int = 0, clock=time.perf_counter) -> dict:
    """Warm-started ``robot.solve`` along a slowly varying tension path (seeded random walk of 0.2 % of
    each tendon's range a step): seconds per solve on ``clock`` (wall time by default;
    ``time.thread_time`` for the CPU time, which a loaded machine disturbs less)."""
    lo, hi = (np.asarray(b, float) for b in robot.tension_bounds)
    rng = np.random.default_rng(seed)
    t = lo + (hi - lo) * (0.3 + 0.4 * rng.random(robot.n_tensions))
    step = 0.002 * (hi - lo)
    eq = robot.solve(t)
    times = []
    for _ in range(int(n)):
        t = np.clip(t + step * rng.standard_normal(robot.n_tensions), lo, hi)
        t0 = clock()
        eq = robot.solve(t, guess=eq)
        times.append(clock() - t0)
    return {"n_solves": len(times), **timing_stats(times, unit="s", keys=("mean", "median", "std"))}


def bench_ann(model, robot, n_single: int = 20000, n_batch: int = 1_000_000, n_physics: int = 50) -> dict:
    from pcr_core.learning.evaluation import batch_throughput

    single = single_query_latency(model, n_single)
    batch = batch_throughput(model, n_batch)
    phys = warm_physics(robot, n_physics)
    speedup = phys["median_s"] / (single["median_us"] * 1e-6)
    machine = machine_info()
    res = {
        "model": model.path,
        "robot": {
            "name": robot.config.name,
            "fingerprint": robot.fingerprint(),
            "n_tensions": robot.n_tensions,
        },
        "single_query": single,
        "batch": batch,
        "warm_physics": phys,
        "speedup_vs_warm_physics": float(speedup),
        "targets": TARGETS,
        "load_average_1min": machine["loadavg"][0] if machine["loadavg"] else None,
        "cpu_count": machine["cpu_count"],
        "machine": machine,
    }
    res["pass"] = {
        "single_query": check(single["median_us"], TARGETS["single_query_us_max"], "max"),
        "speedup": check(speedup, TARGETS["speedup_vs_warm_physics_min"], "min"),
        "batch": check(batch["queries_per_s"], TARGETS["batch_queries_per_s_min"], "min"),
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
        (
            f"warm physics solve, robot {res['robot']['name']} (median)",
            f"{p['median_s'] * 1e3:.3f} ms",
            "",
            "",
        ),
        (
            "speed-up vs warm physics",
            f"{res['speedup_vs_warm_physics']:.0f}x",
            ">= 100x",
            mark(ok["speedup"]),
        ),
        (f"ANN batch ({b['n']:.0e} targets)", f"{b['queries_per_s']:.3g} /s", ">= 1e6 /s", mark(ok["batch"])),
    ]
    return format_rows(rows, head=("metric", "value", "target", "")) + "\n" + load_line(res.get("machine"))
