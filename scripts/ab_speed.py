#!/usr/bin/env python3
"""Interleaved A/B of the paper robot's speed between two source trees (issue 19, "Speed").

Each round runs one fresh worker process per tree (``PYTHONPATH`` = the tree; the order alternates
from round to round, so that a drift of the machine's speed reaches both alike). A worker times, with
the benchmarks' own code of its tree:

- the warm forward solve of the ``paper`` and ``accurate`` presets: ``pcr bench statics``' warm path
  (``pcr_core.bench.statics.tension_path`` / ``warm_times``: a seeded random walk of 0.2 N steps,
  each solve warm-started from the previous equilibrium), per-solve wall and thread CPU time;
- the tracking inverse: ``pcr bench inverse``' tracking circle (``pcr_core.bench.inverse.run``, the
  default robot, each query warm-started from the previous answer), with the warm forward solves of
  the same tension steps timed interleaved.

Printed: every round's medians per tree, the per-round ratio new / base, and the median of those
ratios, with the load average before and after; ``--json FILE`` writes everything. Both trees must
have their numba kernels compiled (``PYTHONPATH=TREE pcr warmup``, or one run of this script: the
first round of a tree with a cold cache is then not a timing). A digest of the warm paths' platform
positions per preset tells whether the two trees' forward results are bit-identical.

    git -C /work/main worktree add /tmp/base0d2 0d2f710
    python scripts/ab_speed.py --base /tmp/base0d2 --rounds 5

``--scaling``: instead, the warm forward solve against the number of legs in this tree, one process,
the robots alternated lap by lap (:data:`SCALING`): six legs against three with the same legs
(accurate orders and three straight tendons per leg; the one-tendon legs of
config/robots/six_leg_one_tendon.yaml), median thread CPU per solve.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
PRESETS = ("paper", "accurate")
#: per worker: (key, label) of the figures compared
FIGURES = (
    ("paper_warm_cpu_us", "paper warm forward, thread CPU"),
    ("paper_warm_wall_us", "paper warm forward, wall"),
    ("accurate_warm_cpu_us", "accurate warm forward, thread CPU"),
    ("accurate_warm_wall_us", "accurate warm forward, wall"),
    ("track_wall_us", "tracking inverse (accurate), wall"),
    ("track_forward_wall_us", "warm forward in the tracking run, wall"),
)


#: (label, robot spec) of the scaling run: pairs of three and six otherwise equal legs
SCALING = (
    ("3 legs x 3 tendons (accurate)", "accurate"),
    ("6 legs x 3 tendons (accurate orders)", {"preset": "accurate", "legs": [{}] * 6}),
    (
        "3 legs x 1 tendon",
        {"legs": [{"tendons": [{"angle_deg": a, "offset": 0.02}]} for a in (90, 270, 90)]},
    ),
    ("6 legs x 1 tendon (six_leg_one_tendon.yaml)", "config/robots/six_leg_one_tendon.yaml"),
)


def scaling(n: int, seed: int, rounds: int) -> dict:
    """Warm forward solves of the :data:`SCALING` robots, alternated: per robot the median over the
    rounds of each round's median thread CPU and wall time per solve (us)."""
    import numpy as np

    from pcr_core.bench.statics import _warm_up, tension_path, warm_times
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.config import resolve_robot

    robots = []
    for label, spec in SCALING:
        robot = ParallelRobot(resolve_robot(spec, base_dir=HERE).config)
        _warm_up(robot)
        robots.append((label, robot, tension_path(robot, n + 1, seed)))
    cpu = {label: [] for label, _, _ in robots}
    wall = {label: [] for label, _, _ in robots}
    iters = {label: [] for label, _, _ in robots}
    for _ in range(rounds):
        for label, robot, path in robots:
            w, c, it, ok = warm_times(robot, path)
            assert all(ok), f"{label}: a warm solve did not converge"
            cpu[label].append(float(np.median(c)) * 1e6)
            wall[label].append(float(np.median(w)) * 1e6)
            iters[label].append(float(np.mean(it)))
    out = {}
    for label, robot, _ in robots:
        out[label] = {
            "legs": robot.n_legs,
            "unknowns": robot.nx,
            "cpu_us": median(cpu[label]),
            "wall_us": median(wall[label]),
            "iterations": median(iters[label]),
            "cpu_us_rounds": cpu[label],
        }
    return out


def worker(n: int, seed: int, track_points: int, laps: int) -> dict:
    """The timings of the tree on ``sys.path`` (run in a fresh process)."""
    import hashlib

    import numpy as np

    import pcr_core
    from pcr_core.bench import inverse as bench_inverse
    from pcr_core.bench.statics import _warm_up, tension_path, warm_times
    from pcr_core.closed_chain import ParallelRobot

    out = {"pcr_core": str(Path(pcr_core.__file__).parent)}
    for preset in PRESETS:
        robot = ParallelRobot.from_preset(preset)
        _warm_up(robot)
        path = tension_path(robot, n + 1, seed)
        wall, cpu, iters, ok = warm_times(robot, path)
        prev, positions = robot.solve(path[0]), []
        for T in path[1:]:
            prev = robot.solve(T, guess=prev)
            positions.append(prev.position)
        out[f"{preset}_warm_wall_us"] = float(np.median(wall)) * 1e6
        out[f"{preset}_warm_cpu_us"] = float(np.median(cpu)) * 1e6
        out[f"{preset}_warm_iterations"] = float(np.mean(iters))
        out[f"{preset}_warm_converged"] = int(sum(ok))
        out[f"{preset}_digest"] = hashlib.sha256(np.ascontiguousarray(positions).tobytes()).hexdigest()[:16]
    robot = ParallelRobot.from_preset("accurate")
    res = bench_inverse.run(robot, (), n=3, seed=seed, track_points=track_points, laps=laps)
    tr = res["tracking"]
    out["track_wall_us"] = tr["time_ms"]["median"] * 1e3
    out["track_forward_wall_us"] = tr["forward_warm_time_ms"]["median"] * 1e3
    out["track_max_error_mm"] = tr["error_mm"]["max"]
    out["track_iterations"] = tr["iterations_mean"]
    return out


def run_worker(tree: Path, args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONUNBUFFERED="1")
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        "--n",
        str(args.n),
        "--seed",
        str(args.seed),
        "--track-points",
        str(args.track_points),
        "--laps",
        str(args.laps),
    ]
    proc = subprocess.run(cmd, env=env, cwd=str(tree), capture_output=True, text=True, timeout=args.timeout)
    if proc.returncode != 0:
        raise SystemExit(f"worker for {tree} failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def median(values):
    v = sorted(values)
    k = len(v)
    return 0.5 * (v[(k - 1) // 2] + v[k // 2])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=Path, default=Path("/tmp/base0d2"), help="the reference tree (A)")
    ap.add_argument("--new", type=Path, default=HERE, help="the tree measured against it (B; this one)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--n", type=int, default=300, help="warm solves per preset and worker")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--track-points", type=int, default=200)
    ap.add_argument("--laps", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=1800.0, help="s per worker")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--scaling", action="store_true", help="the scaling with legs (this tree only)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scaling:
        load0 = os.getloadavg()
        res = scaling(args.n, args.seed, args.rounds)
        labels = [label for label, _ in SCALING]
        for label in labels:
            r = res[label]
            print(
                f"{label:<45} {r['legs']} legs, {r['unknowns']:3d} unknowns: warm {r['cpu_us']:7.1f} us "
                f"thread CPU ({r['wall_us']:.1f} wall), {r['iterations']:.2f} iterations"
            )
        for three, six in ((labels[0], labels[1]), (labels[2], labels[3])):
            print(f"six / three legs ({six}): {res[six]['cpu_us'] / res[three]['cpu_us']:.2f}x (thread CPU)")
        print(f"load average (1 min) {load0[0]:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
        return 0
    if args.worker:
        print(json.dumps(worker(args.n, args.seed, args.track_points, args.laps)))
        return 0
    trees = {"base": args.base.resolve(), "new": args.new.resolve()}
    rounds = []
    for i in range(args.rounds):
        order = ("base", "new") if i % 2 == 0 else ("new", "base")
        load0 = os.getloadavg()
        t0 = time.time()
        r = {name: run_worker(trees[name], args) for name in order}
        r["order"], r["load_before"], r["load_after"] = order, load0, os.getloadavg()
        r["seconds"] = time.time() - t0
        rounds.append(r)
        cells = "  ".join(
            f"{key[:-3]} {r['base'][key]:.1f}/{r['new'][key]:.1f} ({r['new'][key] / r['base'][key]:.3f}x)"
            for key, _ in FIGURES
        )
        print(f"round {i + 1} ({'-'.join(order)}, load {load0[0]:.1f}->{r['load_after'][0]:.1f}): {cells}")
        sys.stdout.flush()
    print(f"\nmedians over {len(rounds)} interleaved rounds (us; ratio = median of per-round new/base):")
    summary = {}
    for key, label in FIGURES:
        b = median([r["base"][key] for r in rounds])
        n = median([r["new"][key] for r in rounds])
        ratio = median([r["new"][key] / r["base"][key] for r in rounds])
        summary[key] = {"base": b, "new": n, "ratio": ratio}
        print(f"  {label:<42} base {b:8.1f}  new {n:8.1f}  ratio {ratio:.3f}x")
    for preset in PRESETS:
        same = all(r["base"][f"{preset}_digest"] == r["new"][f"{preset}_digest"] for r in rounds)
        summary[f"{preset}_bit_identical"] = same
        print(f"  {preset} warm-path positions bit-identical between the trees: {same}")
    loads = [r["load_before"][0] for r in rounds] + [rounds[-1]["load_after"][0]]
    span = f"{min(loads):.1f}-{max(loads):.1f}"
    print(f"  load average (1 min) during the run: {span} on {os.cpu_count()} CPUs")
    if args.json:
        args.json.write_text(
            json.dumps(
                {"trees": {k: str(v) for k, v in trees.items()}, "rounds": rounds, "summary": summary},
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
