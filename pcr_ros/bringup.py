"""bringup: inverse_node + simulator_node + trajectory_node in one process (no ros2 launch needed).

``bringup [--ros-args ...]`` runs the three nodes until Ctrl-C, or until the trajectory's cycles are
done (trajectory ``exit_when_done``). ROS arguments apply to every node (``-p name:=value``) or to one
(``-p inverse_node:feedback_enabled:=true``).

``bringup --demo`` is the README's main job: track a 10 mm circle (50 Hz, 4 s period, 3 cycles) on
the shipped model, first with the ANN alone, then with the integral correction; prints the tracking RMS
of both and writes ``out/demo/{ann,ann_integral}.{png,csv}``, the runs as rosbag2 recordings
``out/demo/{ann,ann_integral}_bag/`` and ``out/demo/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEMO_OUT = Path("out/demo")


def _parse(argv):
    from rclpy.utilities import remove_ros_args

    p = argparse.ArgumentParser(
        prog="bringup", description=__doc__.split("\n\n")[0], epilog="ROS arguments go after --ros-args."
    )
    p.add_argument("--demo", action="store_true", help="closed-loop demo (see module doc)")
    p.add_argument("--out", type=Path, default=DEMO_OUT, help="demo output directory (default out/demo)")
    p.add_argument("--cycles", type=int, default=3, help="demo cycles per run (default 3)")
    p.add_argument("--period", type=float, default=4.0, help="demo period, s (default 4)")
    p.add_argument("--radius", type=float, default=0.01, help="demo circle radius, m (default 0.01)")
    p.add_argument("--rate", type=float, default=50.0, help="demo setpoint rate, Hz (default 50)")
    return p.parse_args(remove_ros_args(args=list(argv))[1:])


def run(argv, trajectory_overrides=(), inverse_overrides=()) -> tuple[int, dict | None]:
    """Run the three nodes once; returns (exit code, trajectory summary)."""
    from pcr_ros.inverse_node import InverseNode
    from pcr_ros.runtime import run_nodes
    from pcr_ros.simulator_node import SimulatorNode
    from pcr_ros.trajectory_node import TrajectoryNode

    made = {}

    def trajectory():
        made["t"] = TrajectoryNode(parameter_overrides=list(trajectory_overrides))
        return made["t"]

    rc = run_nodes(
        [lambda: InverseNode(parameter_overrides=list(inverse_overrides)), SimulatorNode, trajectory],
        argv,
        "bringup",
    )
    node = made.get("t")
    return rc, (None if node is None else node.summary)


def _fresh(path: Path) -> Path:
    """A demo output bag path: the previous demo's recording there is replaced."""
    import shutil

    shutil.rmtree(path, ignore_errors=True)
    return path


def demo(args, argv) -> int:
    from rclpy.parameter import Parameter

    from pcr_ros.runtime import interrupted

    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    runs = (("ann", False, "ANN alone"), ("ann_integral", True, "ANN with the integral correction"))
    for name, feedback, controller in runs:
        traj = [
            Parameter("shape", value="circle"),
            Parameter("size", value=float(args.radius)),
            Parameter("period", value=float(args.period)),
            Parameter("cycles", value=int(args.cycles)),
            Parameter("rate_hz", value=float(args.rate)),
            Parameter("output_csv", value=str(args.out / f"{name}.csv")),
            Parameter("output_plot", value=str(args.out / f"{name}.png")),
            Parameter("plot_title", value=controller),
            Parameter("bag_path", value=str(_fresh(args.out / f"{name}_bag"))),
        ]
        inv = [Parameter("feedback_enabled", value=feedback)]
        print(
            f"[demo] {name}: circle r={args.radius * 1e3:g} mm, {args.period:g} s period, "
            f"{args.cycles} cycles at {args.rate:g} Hz, integral correction {'on' if feedback else 'off'}",
            flush=True,
        )
        rc, summary = run(argv, traj, inv)
        if interrupted():
            print(f"[demo] {name}: stopped by a signal; outputs so far are in {args.out}", file=sys.stderr)
            return 0
        if rc != 0 or not summary or not summary.get("samples"):
            print(f"[demo] {name}: failed (exit {rc})", file=sys.stderr)
            return rc or 1
        results[name] = summary
    (args.out / "summary.json").write_text(json.dumps(results, indent=2))
    print("\n[demo] closed-loop tracking, trajectory -> inverse (ANN) -> simulator (GVS statics):")
    print(f"  {'run':<14}{'RMS [mm]':>10}{'max [mm]':>10}{'last cycle RMS [mm]':>22}  plot")
    for name, s in results.items():
        print(
            f"  {name:<14}{s['rms_m'] * 1e3:>10.3f}{s['max_m'] * 1e3:>10.3f}"
            f"{s['cycles'][-1]['rms_m'] * 1e3:>22.3f}  {s.get('plot', '-')}"
        )
    print(f"  summary: {args.out / 'summary.json'}")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = _parse(argv)
    if args.demo:
        return demo(args, argv)
    rc, _ = run(argv)
    return rc


if __name__ == "__main__":
    sys.exit(main())
