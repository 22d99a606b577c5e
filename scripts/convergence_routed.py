#!/usr/bin/env python3
"""Convergence study of the example robots (docs/model.md, "Convergence of routed tendons").

For every example file the statics solver takes: the helical robot (config/robots/helical_3x3.yaml),
the converging one (four_leg_two_tendon.yaml), the six-leg one (six_leg_one_tendon.yaml) and the
paper robot's file (paper.yaml): the platform position for each discretisation (strain orders,
Gauss points) against a high-order reference (all modes order 6, 10 Gauss points), over seeded
random tension vectors in the bounds plus extremes (all at the lower bound, all at the upper, each
tendon alone at the upper, each leg's tendons at the upper), and the cost of each discretisation:
the thread-CPU time of one warm solve (median over interleaved rounds of warm solves along a slowly
varying tension path, pcr_core.bench.ann.warm_physics). Writes the table (JSON) and the figure (max
error against DOF per leg, the 0.01 mm line). Each file ships the lowest order that is within
0.01 mm with a margin (docs/model.md).

    python scripts/convergence_routed.py --out docs        # docs/convergence_routed.{json,png}
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = {
    "helical_3x3": ROOT / "config" / "robots" / "helical_3x3.yaml",
    "four_leg_two_tendon": ROOT / "config" / "robots" / "four_leg_two_tendon.yaml",
    "six_leg_one_tendon": ROOT / "config" / "robots" / "six_leg_one_tendon.yaml",
    "paper": ROOT / "config" / "robots" / "paper.yaml",
}
TARGET_MM = 0.01


def _all(order: int) -> dict:
    from pcr_core.strain_basis import STRAIN_MODES

    return {m: int(order) for m in STRAIN_MODES}


def cases() -> list:
    """(label, orders, Gauss points) compared against the reference."""
    from pcr_core.config import ACCURATE_ORDERS, PAPER_ORDERS

    out = [("paper (bx,by,el order 0; 5 Gauss)", dict(PAPER_ORDERS), 5)]
    out += [(f"all modes order {o}; 5 Gauss", _all(o), 5) for o in range(5)]
    out += [(f"accurate preset; {g} Gauss", dict(ACCURATE_ORDERS), g) for g in (3, 5, 8)]
    out += [("all modes order 2; 8 Gauss", _all(2), 8), ("all modes order 3; 8 Gauss", _all(3), 8)]
    return out


REFERENCE = ("reference (all modes order 6; 10 Gauss)", _all(6), 10)


def tensions(robot, n_random: int, seed: int) -> np.ndarray:
    """Seeded random tension vectors in the bounds, then the extremes (module docstring)."""
    lo, hi = robot.tension_bounds
    ext = [lo.copy(), hi.copy()]
    for j in range(robot.n_tensions):
        t = lo.copy()
        t[j] = hi[j]
        ext.append(t)
    start = np.concatenate([[0], np.cumsum(robot.tendons_per_leg)])
    for a, b in zip(start[:-1], start[1:]):
        t = lo.copy()
        t[a:b] = hi[a:b]
        ext.append(t)
    rng = np.random.default_rng(seed)
    return np.vstack([lo + (hi - lo) * rng.random((n_random, robot.n_tensions)), np.array(ext)])


def warm_solve_cpu(robots: list, rounds: int, n: int, seed: int) -> list:
    """Thread-CPU seconds of one warm solve for each robot: ``rounds`` rounds, each robot in turn on
    the same seeded tension path of ``n`` warm solves; the median of the rounds' medians."""
    from pcr_core.bench.ann import warm_physics

    per = [[] for _ in robots]
    for k in range(rounds):
        for times, r in zip(per, robots):
            times.append(warm_physics(r, n, seed + k, clock=time.thread_time)["median_s"])
    return [float(np.median(t)) for t in per]


def study(name: str, path: Path, n_random: int, seed: int, warm: int = 40, rounds: int = 3) -> dict:
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.config import RobotConfig

    base = RobotConfig.from_file(path)

    def robot(orders, n_gauss):
        return ParallelRobot(dataclasses.replace(base, orders=orders, n_gauss=n_gauss))

    ref_robot = robot(*REFERENCE[1:])
    T = tensions(ref_robot, n_random, seed)
    ref = ref_robot.solve_batch(T)
    rows, robots = [], []
    for label, orders, n_gauss in cases():
        r = robot(orders, n_gauss)
        robots.append(r)
        b = r.solve_batch(T)
        good = ref.converged & b.converged
        d = np.linalg.norm(b.positions - ref.positions, axis=1)[good] * 1e3
        rows.append(
            {
                "case": label,
                "dof_per_leg": r.n_dof,
                "n_gauss": n_gauss,
                "max_mm": float(d.max()),
                "median_mm": float(np.median(d)),
                "converged": int(b.converged.sum()),
                "compared": int(good.sum()),
            }
        )
        print(f"{name:<20} {label:<38} {r.n_dof:>3} {d.max():10.2e} {np.median(d):10.2e}", file=sys.stderr)
    for row, t in zip(rows, warm_solve_cpu(robots, rounds, warm, seed)):
        row["warm_ms"] = t * 1e3
    return {
        "robot": name,
        "file": str(path.relative_to(ROOT)),
        "n_tensions": int(len(T)),
        "n_random": n_random,
        "seed": seed,
        "reference": REFERENCE[0],
        "reference_converged": int(ref.converged.sum()),
        "file_orders": {m: int(o) for m, o in base.orders.items()},
        "file_n_gauss": int(base.n_gauss),
        "warm_timing": {
            "clock": "thread CPU",
            "rounds": rounds,
            "solves_per_round": warm,
            "load_average_1min": os.getloadavg()[0],
        },
        "rows": rows,
    }


def table(res: dict) -> str:
    lines = [
        f"{'discretisation':<38} {'dof/leg':>7} {'max mm':>10} {'median mm':>10} {'conv':>7} {'warm ms':>8}"
    ]
    for r in res["rows"]:
        lines.append(
            f"{r['case']:<38} {r['dof_per_leg']:>7} {r['max_mm']:10.2e} {r['median_mm']:10.2e} "
            f"{r['converged']:>3}/{res['n_tensions']} {r['warm_ms']:8.3f}"
        )
    return "\n".join(lines)


def plot(results: list, path: Path) -> Path:
    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for k, res in enumerate(results):
        rows = [r for r in res["rows"] if "5 Gauss" in r["case"] and "accurate" not in r["case"]]
        ax.semilogy(
            [r["dof_per_leg"] for r in rows],
            [r["max_mm"] for r in rows],
            "o-",
            color=f"C{k}",
            label=f"{res['robot']}: 5 Gauss points",
        )
        eight = [r for r in res["rows"] if "8 Gauss" in r["case"]]
        ax.semilogy(
            [r["dof_per_leg"] for r in eight],
            [r["max_mm"] for r in eight],
            "s",
            color=f"C{k}",
            mfc="none",
            label=f"{res['robot']}: 8 Gauss points",
        )
    ax.axhline(TARGET_MM, color="k", lw=0.8, ls="--", label=f"{TARGET_MM} mm")
    ax.set(
        xlabel="strain coordinates per leg (paper: 3; all modes order n: 6 (n + 1))",
        ylabel="max platform position error (mm)",
        title="example robots: platform position vs the order-6, 10-Gauss reference",
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="docs", help="folder for convergence_routed.json and .png (default docs)")
    p.add_argument("--n", type=int, default=48, help="random tension vectors per robot (default 48)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warm", type=int, default=40, help="warm solves per round and case (default 40)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds (default 3)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = [study(name, path, args.n, args.seed, args.warm, args.rounds) for name, path in ROBOTS.items()]
    (out / "convergence_routed.json").write_text(json.dumps(results, indent=1) + "\n")
    plot(results, out / "convergence_routed.png")
    for res in results:
        print(
            f"\n{res['robot']} ({res['file']}), {res['n_tensions']} tension vectors, warm solve: thread CPU, "
            f"load {res['warm_timing']['load_average_1min']:.1f}\n{table(res)}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
