#!/usr/bin/env python3
"""Interleaved A/B of the paper robot's speed between two source trees (issue 19, "Speed").

One long-lived worker process per tree (``PYTHONPATH`` = the tree), both warmed up first; then, round
after round, each task runs one lap in the base worker and one in the new worker, the order
alternating from round to round, so that the machine's speed drifts (tens of percent over seconds on
a shared machine) reach both alike. A lap, with the benchmarks' own code of its tree:

- ``paper`` / ``accurate``: the warm forward solve, ``pcr bench statics``' warm path
  (``pcr_core.bench.statics.tension_path`` / ``warm_times``: a seeded random walk of 0.2 N steps,
  each solve warm-started from the previous equilibrium); the lap's median wall and thread CPU time
  per solve;
- ``track``: ``pcr bench inverse``' tracking circle (the default robot, the circle through the middle
  of its shipped workspace, each query warm-started from the previous answer), with the warm forward
  solve of the same tension step timed after each query (as the benchmark does); the lap's medians.

Printed: per figure the median over the rounds of each tree's lap medians and the median of the
per-round ratios new / base, with the load average; ``--json FILE`` writes every lap. Both trees
must have their numba kernels compiled (``PYTHONPATH=TREE pcr warmup``). A digest of the warm paths'
platform positions per preset tells whether the two trees' forward results are bit-identical.

    git worktree add ../base0d2 0d2f710        # the reference tree, outside this one
    python scripts/ab_speed.py --base ../base0d2 --rounds 15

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
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
PRESETS = ("paper", "accurate")
TASKS = ("paper", "accurate", "track")
#: the laps' figures compared: (task, key, label)
FIGURES = (
    ("paper", "cpu_us", "paper warm forward, thread CPU"),
    ("paper", "wall_us", "paper warm forward, wall"),
    ("accurate", "cpu_us", "accurate warm forward, thread CPU"),
    ("accurate", "wall_us", "accurate warm forward, wall"),
    ("track", "cpu_us", "tracking inverse (accurate), thread CPU"),
    ("track", "wall_us", "tracking inverse (accurate), wall"),
    ("track", "forward_wall_us", "warm forward in the tracking run, wall"),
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


def serve(n: int, seed: int, track_points: int) -> None:
    """The worker: warm up, print the warm paths' digests, then run one lap per task name read from
    stdin and print its result, one JSON line each (until stdin closes)."""
    import hashlib
    import time

    import numpy as np

    from pcr_core.bench.statics import _warm_up, tension_path, warm_times
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.workspace import ReachableWorkspace

    paths, robots, digests = {}, {}, {}
    for preset in PRESETS:
        robot = robots[preset] = ParallelRobot.from_preset(preset)
        _warm_up(robot)
        path = paths[preset] = tension_path(robot, n + 1, seed)
        prev, positions = robot.solve(path[0]), []
        for T in path[1:]:
            prev = robot.solve(T, guess=prev)
            positions.append(prev.position)
        digests[preset] = hashlib.sha256(np.ascontiguousarray(positions).tobytes()).hexdigest()[:16]
    robot = robots["accurate"]
    lo, hi = ReachableWorkspace.load_or_compute(robot).bounds  # pcr bench inverse's circle
    centre = np.array([0.0, 0.0, 0.5 * (lo[2] + hi[2])])
    radius = 0.25 * min(hi[0] - lo[0], hi[1] - lo[1])
    th = np.linspace(0.0, 2.0 * np.pi, track_points, endpoint=False)
    circle = centre + radius * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)
    state = {"inv": robot.inverse(circle[0])}
    state["eq"] = robot.solve(state["inv"].tensions)

    def track_lap() -> dict:
        wall, cpu, fwd, err = [], [], [], []
        for p in circle:
            c0, t0 = time.thread_time(), time.perf_counter()
            state["inv"] = robot.inverse(p, guess=state["inv"])
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            err.append(state["inv"].error)
            t0 = time.perf_counter()
            state["eq"] = robot.solve(state["inv"].tensions, guess=state["eq"])
            fwd.append(time.perf_counter() - t0)
        return {
            "wall_us": float(np.median(wall)) * 1e6,
            "cpu_us": float(np.median(cpu)) * 1e6,
            "forward_wall_us": float(np.median(fwd)) * 1e6,
            "max_error_m": float(max(err)),
        }

    track_lap()  # a lap of warm-up
    print(json.dumps({"ready": True, "digests": digests}), flush=True)
    for line in sys.stdin:
        task = line.strip()
        if task == "track":
            out = track_lap()
        else:
            wall, cpu, iters, ok = warm_times(robots[task], paths[task])
            out = {
                "wall_us": float(np.median(wall)) * 1e6,
                "cpu_us": float(np.median(cpu)) * 1e6,
                "iterations": float(np.mean(iters)),
                "converged": int(sum(ok)),
            }
        print(json.dumps(out), flush=True)


class Worker:
    """The serving worker process of one tree."""

    def __init__(self, tree: Path, args):
        env = dict(os.environ, PYTHONPATH=str(tree), PYTHONUNBUFFERED="1")
        cmd = [sys.executable, str(Path(__file__).resolve()), "--serve", "--n", str(args.n)]
        cmd += ["--seed", str(args.seed), "--track-points", str(args.track_points)]
        self.tree = tree
        self.proc = subprocess.Popen(
            cmd, env=env, cwd=str(tree), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the worker of {self.tree} ended (exit {self.proc.wait()})")
        return json.loads(line)

    def lap(self, task: str) -> dict:
        self.proc.stdin.write(task + "\n")
        self.proc.stdin.flush()
        return self.read()

    def close(self) -> None:
        if self.proc.stdin and not self.proc.stdin.closed:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def median(values):
    v = sorted(values)
    k = len(v)
    return 0.5 * (v[(k - 1) // 2] + v[k // 2])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=Path, help="the reference tree (A), e.g. a worktree of 0d2f710")
    ap.add_argument("--new", type=Path, default=HERE, help="the tree measured against it (B; this one)")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--n", type=int, default=300, help="warm solves per lap")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--track-points", type=int, default=200, help="tracking queries per lap")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--scaling", action="store_true", help="the scaling with legs (this tree only)")
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        serve(args.n, args.seed, args.track_points)
        return 0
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
    if args.base is None:
        ap.error("--base TREE is needed (the reference tree), except with --scaling")
    trees = {"base": args.base.resolve(), "new": args.new.resolve()}
    workers = {}
    try:
        for name, tree in trees.items():
            workers[name] = Worker(tree, args)
        ready = {name: w.read() for name, w in workers.items()}
        load0 = os.getloadavg()
        laps = {task: {"base": [], "new": []} for task in TASKS}
        for i in range(args.rounds):
            order = ("base", "new") if i % 2 == 0 else ("new", "base")
            for task in TASKS:
                for name in order:
                    laps[task][name].append(workers[name].lap(task))
            print(
                f"round {i + 1}/{args.rounds} ({'-'.join(order)}, load {os.getloadavg()[0]:.1f})", flush=True
            )
        load1 = os.getloadavg()
    finally:
        for w in workers.values():
            w.close()
    print(f"\nmedians over {args.rounds} interleaved rounds (us; ratio = median of per-round new/base):")
    summary = {}
    for task, key, label in FIGURES:
        b = [lap[key] for lap in laps[task]["base"]]
        n = [lap[key] for lap in laps[task]["new"]]
        ratio = median([y / x for x, y in zip(b, n)])
        summary[f"{task}_{key}"] = {"base": median(b), "new": median(n), "ratio": ratio}
        print(f"  {label:<42} base {median(b):8.1f}  new {median(n):8.1f}  ratio {ratio:.3f}x")
    for preset in PRESETS:
        same = ready["base"]["digests"][preset] == ready["new"]["digests"][preset]
        summary[f"{preset}_bit_identical"] = same
        print(f"  {preset} warm-path positions bit-identical between the trees: {same}")
    print(f"  load average (1 min) {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} CPUs")
    if args.json:
        result = {"trees": {k: str(v) for k, v in trees.items()}, "laps": laps, "summary": summary}
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
