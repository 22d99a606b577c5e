#!/usr/bin/env python3
"""Issue 17's workflow on the simulated mismatched plant: record calibration data, evaluate a robot.

    python scripts/calibration_run.py record --out DIR [--plan FILE | --n 150 --dwell 0.8] [--noise 5e-5]
    python scripts/calibration_run.py evaluate --out DIR NAME=ROBOT ... [--model NAME=MODEL]
        [--ann NAME=MODEL]

Every run is the three installed node executables in their own processes on ROS_DOMAIN_ID (as
``ros2 run`` starts them): simulator_node with the plant file (default config/plant_mismatch.yaml),
inverse_node, trajectory_node with ``bag_path``. ``record`` plays an excitation plan (a waypoints CSV
of x,y,z rows, each point repeated for its dwell, as ``pcr calibrate plan`` writes it; without
``--plan`` random targets in the starting robot's workspace) on the uncalibrated robot in physics
mode, and writes the settled samples (pcr_core.recordings) as samples.csv next to the bag.
``evaluate`` runs, for each ROBOT (a robot file, or '' for the uncalibrated default robot), open loop
(no integral correction) on a noise-free plant: held-out points with a dwell (settled error), the
default circle with ``feedforward_time`` = the plant's lag (stamp-paired RMS), then with the integral
correction on the circle twice as fast; and writes report.json and the side-by-side figure. Errors are
taken on ``platform_pose`` (noise-free), paired with the setpoint by stamp.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "config" / "plant_mismatch.yaml"
RATE_HZ = 50.0  # trajectory_node's default setpoint rate
SETTLE_S = 0.25
RUNS = ("heldout", "circle", "circle_fast_integral")


def log(msg: str) -> None:
    print(f"[calibration] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------- the loop
def wait_ready(node, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and node.alive:
        if "ready:" in node.log:
            return True
        time.sleep(0.2)
    return "ready:" in node.log


def run_loop(out: Path, name: str, sim: dict, inv: dict, traj: dict, timeout: float = 1200.0) -> dict:
    """simulator_node + inverse_node, then trajectory_node until it ends; returns its summary with the
    wall times (start-up, run) and the node logs saved in ``out``."""
    from pcr_ros.bench.harness import NodeProcess, random_domain_id

    out.mkdir(parents=True, exist_ok=True)
    domain, ns = random_domain_id(), f"/cal_{name}"
    t0 = time.monotonic()
    nodes = [
        NodeProcess("simulator_node", domain, sim, namespace=ns),
        NodeProcess("inverse_node", domain, inv, namespace=ns),
    ]
    traj_node = None
    try:
        for n in nodes:
            if not wait_ready(n, 600):
                raise RuntimeError(f"{n.name} did not start:\n{n.log[-2000:]}")
        t1 = time.monotonic()
        traj_node = NodeProcess("trajectory_node", domain, traj, namespace=ns)
        rc = traj_node.wait(timeout)
        t2 = time.monotonic()
    finally:
        for n in [traj_node, *nodes]:
            if n is not None:
                n.stop()
                (out / f"{name}.{n.name}.log").write_text(n.log)
    text = traj_node.log
    if rc != 0 or "summary " not in text:
        raise RuntimeError(f"trajectory_node exited {rc}:\n{text[-2000:]}")
    summary = json.loads(text.split("summary ", 1)[1].splitlines()[0])
    summary.update(startup_s=round(t1 - t0, 1), run_s=round(t2 - t1, 1))
    return summary


def dwell_rows(points: np.ndarray, dwell_s: float) -> np.ndarray:
    """Each point repeated for its dwell at trajectory_node's default rate (a waypoints plan)."""
    return np.repeat(points, max(2, int(round(dwell_s * RATE_HZ))), axis=0)


def write_plan(rows: np.ndarray, path: Path) -> Path:
    np.savetxt(path, rows, delimiter=",", header="x,y,z", comments="", fmt="%.9f")
    return path


def workspace_points(robots, n: int, seed: int, margin: float = 5e-4) -> np.ndarray:
    """``n`` random targets inside every robot's reachable workspace, ``margin`` m inside the hulls."""
    from pcr_core.workspace import ReachableWorkspace

    spaces = [ReachableWorkspace.load_or_compute(r) for r in robots]
    rng = np.random.default_rng(seed)
    out = np.empty((0, 3))
    while len(out) < n:
        c = spaces[0].sample(4 * n, rng, margin=-margin)
        keep = np.ones(len(c), bool)
        for ws in spaces[1:]:
            keep &= ws.contains(c, margin=-margin)
        out = np.vstack([out, c[keep]])
    return out[:n]


def make_robot(spec: str):
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.config import RobotConfig

    if spec in ("", "accurate", "paper"):
        return ParallelRobot.from_preset(spec or "accurate")
    return ParallelRobot(RobotConfig.from_file(spec))


def plant_robot(plant_file: Path):
    from pcr_core.plant import Plant

    return Plant.from_file(plant_file).robot


# ------------------------------------------------------------------------------------ pairing
def stamped(msgs: dict, name: str):
    """(log ns, stamp ns, (n, 3) positions) of a recorded PointStamped / PoseStamped topic."""
    from pcr_ros.recording import _topic

    got = _topic(msgs, name)
    stamp = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got], dtype=np.int64)
    points = (m.point if hasattr(m, "point") else m.pose.position for _, m in got)
    pos = np.array([[p.x, p.y, p.z] for p in points])
    return np.array([t for t, _ in got], dtype=np.int64), stamp, pos.reshape(-1, 3)


def pose_errors(bag: Path):
    """Each noise-free ``platform_pose`` against the setpoint whose stamp it carries: (log ns of the
    pose, index of the setpoint, error vectors (n, 3) m) and the setpoints (log ns, positions)."""
    from pcr_ros.recording import read_bag

    msgs = read_bag(bag)
    t_log, t_stamp, targets = stamped(msgs, "target_stamped")
    p_log, p_stamp, poses = stamped(msgs, "platform_pose")
    index = {s: i for i, s in enumerate(t_stamp.tolist())}
    k = np.array([index.get(s, -1) for s in p_stamp.tolist()])
    ok = k >= 0
    return p_log[ok], k[ok], poses[ok] - targets[k[ok]], t_log, targets


def settled_errors(bag: Path, settle_s: float = SETTLE_S) -> np.ndarray:
    """Per dwell of the setpoint: the error (3,) m of the last pose paired with it that came at least
    ``settle_s`` after the dwell began (the setpoint unchanged)."""
    p_log, k, err, t_log, targets = pose_errors(bag)
    change = np.r_[True, np.any(np.abs(np.diff(targets, axis=0)) > 1e-12, axis=1)]
    dwell = np.cumsum(change) - 1
    start = t_log[change]
    d = dwell[k]
    ok = p_log - start[d] >= settle_s * 1e9
    last = {}
    for i in np.flatnonzero(ok):
        last[d[i]] = i
    return err[sorted(last.values())]


def stats_mm(err: np.ndarray) -> dict:
    n = np.linalg.norm(err, axis=1) * 1e3
    p50, p95 = np.percentile(n, [50, 95])
    return {
        "n": int(n.size),
        "rms_mm": float(np.sqrt(np.mean(n**2))),
        "p50_mm": float(p50),
        "p95_mm": float(p95),
        "max_mm": float(n.max()),
    }


def running_errors(bag: Path, skip_s: float) -> np.ndarray:
    """Stamp-paired pose errors of a path run after its first ``skip_s`` s of setpoints (waiting and
    settling at the first point)."""
    p_log, k, err, t_log, _ = pose_errors(bag)
    return err[p_log >= t_log[0] + skip_s * 1e9]


# ------------------------------------------------------------------------------------ commands
def record(args) -> dict:
    out = Path(args.out)
    if (out / "bag").exists():
        raise SystemExit(f"calibration: {out / 'bag'} exists; choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    if args.plan:
        from pcr_ros.trajectories import load_waypoints

        rows = load_waypoints(args.plan)
        plan = Path(args.plan)
    else:
        points = workspace_points([make_robot(args.robot)], args.n, args.seed)
        rows = dwell_rows(points, args.dwell)
        plan = write_plan(rows, out / "plan.csv")
    log(f"recording {len(rows)} setpoints ({len(rows) / RATE_HZ:.1f} s at {RATE_HZ:g} Hz) on {args.plant}")
    t0 = time.monotonic()
    summary = run_loop(
        out,
        "record",
        {"robot": str(args.plant), "noise_std": args.noise, "seed": args.seed},
        {"mode": "physics", "robot": args.robot, "tension_max": args.tension_max},
        {
            "shape": "waypoints",
            "waypoints_file": str(plan),
            "period": len(rows) / RATE_HZ,
            "rate_hz": RATE_HZ,
            "cycles": 1,
            "bag_path": str(out / "bag"),
        },
    )
    from pcr_core.recordings import read_bag, write_csv
    from pcr_core.recordings import summary as counts

    t1 = time.monotonic()
    samples = read_bag(str(out / "bag"), len(make_robot(args.robot).tension_bounds[0]))
    read_s = time.monotonic() - t1
    csv = write_csv(samples, out / "samples.csv")
    report = {
        "plan": str(plan),
        "setpoints": int(len(rows)),
        **counts(samples),
        "csv": str(csv),
        "bag": str(out / "bag"),
        "startup_s": summary["startup_s"],
        "run_s": summary["run_s"],
        "read_s": round(read_s, 2),
        "total_s": round(time.monotonic() - t0, 1),
    }
    (out / "record.json").write_text(json.dumps(report, indent=1))
    return report


def evaluate(args) -> dict:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robots = dict(r.split("=", 1) for r in args.robots)
    anns = dict(a.split("=", 1) for a in args.ann)
    plant = plant_robot(Path(args.plant))
    everyone = [plant, *(make_robot(r) for r in robots.values())]
    points = workspace_points(everyone, args.points, args.seed, 1e-3)
    plan = write_plan(dwell_rows(points, args.dwell), out / "heldout.csv")
    sim = {"robot": str(args.plant), "noise_std": 0.0}
    lag = args.lag
    report = {"plant": str(args.plant), "heldout_points": int(len(points)), "feedforward_time_s": lag}
    models = dict(m.split("=", 1) for m in args.model)  # inverse_node needs a model for its robot
    runs = []
    for name, robot in robots.items():
        extra = {"model_path": models[name]} if name in models else {}
        runs.append((name, {"mode": "physics", "robot": robot, **extra}))
    runs += [(name, {"mode": "ann", "model_path": model}) for name, model in anns.items()]
    for name, inv in runs:
        r = report.setdefault(name, {"inverse": inv})
        n_rows = len(np.loadtxt(plan, delimiter=",", skiprows=1))
        if "heldout" in args.runs:
            r["settled"] = _heldout(out, name, sim, inv, plan, n_rows)
        for key, period, extra in (
            ("circle", 4.0, {"feedforward_time": lag}),
            ("circle_fast_integral", 2.0, {"feedforward_time": lag, "feedback_enabled": True}),
        ):
            if key not in args.runs:
                continue
            s = run_loop(
                out,
                f"{name}_{key}",
                sim,
                {**inv, **extra},
                {
                    "shape": "circle",
                    "period": period,
                    "cycles": 3,
                    "bag_path": str(out / f"{name}_{key}_bag"),
                    "output_csv": str(out / f"{name}_{key}.csv"),
                },
            )
            r[key] = stats_mm(running_errors(out / f"{name}_{key}_bag", 1.0))
            r[key]["trajectory_rms_mm"] = round(1e3 * s["rms_m"], 4)  # vs the latest setpoint
        log(f"{name}: {json.dumps(r)}")
        (out / "report.json").write_text(json.dumps(report, indent=1))
    if "circle_fast_integral" in args.runs:
        report["figure"] = str(figure(out, [n for n, _ in runs], Path(args.figure) if args.figure else None))
    (out / "report.json").write_text(json.dumps(report, indent=1))
    return report


def _heldout(out: Path, name: str, sim: dict, inv: dict, plan: Path, n_rows: int) -> dict:
    """The held-out points with their dwell, open loop: the settled error statistics."""
    s = run_loop(
        out,
        f"{name}_heldout",
        sim,
        inv,
        {
            "shape": "waypoints",
            "waypoints_file": str(plan),
            "period": n_rows / RATE_HZ,
            "cycles": 1,
            "bag_path": str(out / f"{name}_heldout_bag"),
        },
    )
    return {**stats_mm(settled_errors(out / f"{name}_heldout_bag")), "run_s": s["run_s"]}


def report(args) -> dict:
    """The figures of an ``evaluate`` folder again, from its bags (no run)."""
    out = Path(args.out)
    rep = {}
    for name in args.names:
        r = rep[name] = {"settled": stats_mm(settled_errors(out / f"{name}_heldout_bag"))}
        for key in ("circle", "circle_fast_integral"):
            r[key] = stats_mm(running_errors(out / f"{name}_{key}_bag", 1.0))
    rep["figure"] = str(figure(out, args.names, Path(args.figure) if args.figure else None))
    return rep


def figure(out: Path, names: list[str], path: Path | None) -> Path:
    """Side by side per robot: the fast circle with the integral correction, top view and the
    stamp-paired error over time."""
    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(2, len(names), figsize=(5.5 * len(names), 8), squeeze=False)
    for j, name in enumerate(names):
        bag = out / f"{name}_circle_fast_integral_bag"
        p_log, k, err, t_log, targets = pose_errors(bag)
        keep = p_log >= t_log[0] + 1e9
        p_log, k, err = p_log[keep], k[keep], err[keep]
        t = 1e-9 * (p_log - p_log[0])
        a = ax[0, j]
        a.plot(targets[k, 0] * 1e3, targets[k, 1] * 1e3, "k--", lw=1, label="target")
        reached = (targets[k] + err) * 1e3
        a.plot(reached[:, 0], reached[:, 1], "C0", lw=1, label="platform")
        a.set(xlabel="x [mm]", ylabel="y [mm]", title=f"{name}: 10 mm circle, 2 s, integral on")
        a.axis("equal")
        a.legend(loc="upper right", fontsize=8)
        a = ax[1, j]
        norm = np.linalg.norm(err, axis=1) * 1e3
        a.plot(t, norm, "C3", lw=1)
        a.set(
            xlabel="time [s]",
            ylabel="|error| [mm] (stamp-paired, platform_pose)",
            title=f"RMS {np.sqrt(np.mean(norm**2)):.3f} mm, max {norm.max():.3f} mm",
        )
        for a in ax[:, j]:
            a.grid(alpha=0.3)
    ymax = max(a.get_ylim()[1] for a in ax[1])
    for a in ax[1]:
        a.set_ylim(0, ymax)
    return save_figure(fig, path or out / "fast_circle.png", dpi=100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record calibration data on the plant")
    r.add_argument("--out", required=True)
    r.add_argument("--plan", default=None, help="waypoints CSV (pcr calibrate plan); default: random")
    r.add_argument("--n", type=int, default=150, help="random plan: points (default 150)")
    r.add_argument("--dwell", type=float, default=0.8, help="random plan: dwell per point, s (0.8)")
    r.add_argument("--robot", default="", help="the robot inverse_node drives ('' = uncalibrated)")
    r.add_argument("--noise", type=float, default=5e-5, help="platform_position noise, m (5e-5)")
    r.add_argument(
        "--tension-max",
        type=float,
        default=19.0,
        help="inverse_node tension_max, N (default 19: 1 N below the bound, so that a tendon's bias "
        "never pushes a command past the bound, where the plant clips and the model does not)",
    )
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--plant", default=str(PLANT))
    e = sub.add_parser("evaluate", help="open-loop and integral runs of robots on the plant")
    e.add_argument("robots", nargs="+", metavar="NAME=ROBOT", help="ROBOT: robot file or '' (uncalibrated)")
    e.add_argument("--ann", action="append", default=[], metavar="NAME=MODEL", help="also an ANN model")
    e.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=MODEL",
        help="model_path of robot NAME's inverse_node (it refuses a model trained for another robot)",
    )
    e.add_argument("--out", required=True)
    e.add_argument("--points", type=int, default=20, help="held-out points (default 20)")
    e.add_argument("--dwell", type=float, default=0.6)
    e.add_argument("--seed", type=int, default=1234, help="held-out points' seed (not the plan's)")
    e.add_argument("--lag", type=float, default=0.03, help="feedforward_time = the plant's lag, s (0.03)")
    e.add_argument("--plant", default=str(PLANT))
    e.add_argument("--figure", default=None, help="figure path (default OUT/fast_circle.png)")
    e.add_argument(
        "--runs",
        type=lambda v: v.split(","),
        default=list(RUNS),
        help=f"comma-separated subset of {','.join(RUNS)} (default all; the figure needs the last)",
    )
    f = sub.add_parser("report", help="the figures of an evaluate folder again, from its bags")
    f.add_argument("names", nargs="+", metavar="NAME")
    f.add_argument("--out", required=True)
    f.add_argument("--figure", default=None)
    args = ap.parse_args(argv)
    rep = {"record": record, "evaluate": evaluate, "report": report}[args.cmd](args)
    print(json.dumps(rep, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
