"""The ``pcr`` commands of the ROS package (entry-point group ``pcr.commands``, see setup.py):
``pcr bench ros`` (end-to-end ROS latency and simulator rate, see :mod:`pcr_ros.bench.latency`),
``pcr plot-run`` (the tracking figures of a recorded run, see :mod:`pcr_ros.recording`) and
``pcr ros send`` / ``pcr ros echo`` (one target to a running inverse_node, one message of a topic:
for an install without the ``ros2`` CLI, see :mod:`pcr_ros.client`).

rclpy is imported inside the handlers only, so ``pcr --help`` stays fast.
"""

from __future__ import annotations

import sys

from pcr_core.cli.common import FIGURE_SUFFIXES, bench_subparsers, output_file, print_json
from pcr_core.errors import PCRInputError


def cmd_bench_ros(args) -> int:
    if args.rates is None:
        args.rates = "200,500,1000" if args.mode == "physics" else "100,500,1000"
    try:
        rates = [float(r) for r in str(args.rates).split(",") if r.strip()]
    except ValueError:
        raise PCRInputError(f"--rates must be comma-separated numbers (Hz), got {args.rates!r}") from None
    if not rates or any(not (0 < r <= 20000) for r in rates):
        raise PCRInputError(f"--rates must be in (0, 20000] Hz, got {args.rates!r}")
    from pcr_ros import node_common

    for flag, spec, value in (
        ("--cpu-dma-latency", node_common.cpu_latency_param(), args.cpu_dma_latency),
        ("--qos-depth", node_common.qos_depth_param(), args.qos_depth),
    ):
        reason = spec.check(value)  # the node's own parameter range
        if reason:
            raise PCRInputError(f"{flag}: {reason}")
    if not (0.1 <= args.duration <= 600):
        raise PCRInputError(f"--duration must be in [0.1, 600] s, got {args.duration}")
    try:
        from pcr_ros.bench import latency
    except ImportError as exc:
        raise PCRInputError(
            f"pcr bench ros needs rclpy ({exc}): pip install 'pcr_ros[ros]' or source a ROS 2 Jazzy install"
        ) from None

    def progress(row):
        if not args.json:
            med = "n/a" if row["median_ms"] is None else f"{row['median_ms']:.3f} ms"
            print(
                f"  {row['rate_hz']:.0f} Hz {row['path']}: median {med}, dropped {row['dropped']}",
                file=sys.stderr,
                flush=True,
            )

    try:
        res = latency.run(
            rates,
            args.duration,
            args.model or "",
            args.sim_rate,
            progress,
            args.mode,
            args.cpu_dma_latency,
            args.qos_depth,
        )
    except (RuntimeError, ValueError, FileNotFoundError) as exc:
        raise PCRInputError(str(exc)) from None
    if args.json:
        print_json(res)
    else:
        print(latency.format_table(res))
    return 0


def cmd_plot_run(args) -> int:
    from pathlib import Path

    from pcr_ros.recording import load_run, plot_run

    src = Path(args.run)
    if not src.exists():
        raise PCRInputError(f"{src}: no such bag directory, .mcap or .csv file")
    default_name = src.stem + "_tracking.png"
    out = output_file(
        args.out or src.with_name(default_name), default_name=default_name, suffixes=FIGURE_SUFFIXES
    )
    try:
        run = load_run(src)
    except (ValueError, OSError) as exc:
        raise PCRInputError(str(exc)) from None
    except Exception as exc:  # anything else a reader raises for a foreign file: one line, no traceback
        raise PCRInputError(f"{src}: cannot read the recording ({type(exc).__name__}: {exc})") from None
    plot_run(run, out, args.title or src.name)
    norm = (run.error**2).sum(axis=1) ** 0.5
    summary = {
        "samples": int(len(run.time)),
        "duration_s": float(run.time[-1]),
        "rms_mm": float((norm**2).mean() ** 0.5 * 1e3),
        "max_mm": float(norm.max() * 1e3),
        "plot": str(out),
    }
    if args.json:
        print_json(summary)
    else:
        print(
            f"{summary['samples']} samples over {summary['duration_s']:.1f} s: RMS {summary['rms_mm']:.3f} "
            "mm, "
            f"max {summary['max_mm']:.3f} mm; figure {out}"
        )
    return 0


def cmd_bench_jitter(args) -> int:
    if not (1.0 <= args.duration <= 3600):
        raise PCRInputError(f"--duration must be in [1, 3600] s, got {args.duration}")
    if not (1.0 <= args.rate <= 2000):
        raise PCRInputError(f"--rate must be in [1, 2000] Hz, got {args.rate}")
    if args.out:
        output_file(args.out)
    try:
        from pcr_ros.bench import jitter
    except ImportError as exc:
        raise PCRInputError(f"pcr bench jitter needs rclpy ({exc})") from None
    from pcr_core.bench.common import emit

    def progress(text):
        if not args.json:
            print(f"  {text}", file=sys.stderr, flush=True)

    try:
        res = jitter.run(args.duration, args.rate, args.mode, args.model or "", progress)
    except (RuntimeError, ValueError, FileNotFoundError) as exc:
        raise PCRInputError(str(exc)) from None
    emit(res, jitter.format_table(res), args.json, args.out)
    return 0


def cmd_ros_send(args) -> int:
    from pcr_core.cli.common import parse_floats

    target = parse_floats(args.target, 3, "--target", "m", "coordinates x,y,z")
    orientation = None
    if args.orientation is not None:
        orientation = parse_floats(args.orientation, 4, "--orientation", "quaternion", "values qx,qy,qz,qw")
        if not any(orientation):
            raise PCRInputError("--orientation: the zero quaternion is no orientation")
    if not (0 < args.timeout <= 3600):
        raise PCRInputError(f"--timeout must be in (0, 3600] s, got {args.timeout}")
    if any(c.isspace() for c in args.frame_id):
        raise PCRInputError(f"--frame-id must be a frame name without spaces, got {args.frame_id!r}")
    from pcr_ros.client import format_answer, send_target

    answer = send_target(target, orientation, args.namespace, args.timeout, args.frame_id)
    if args.json:
        print_json(answer.to_dict())
    else:
        print(format_answer(answer))
    return 0


def cmd_ros_echo(args) -> int:
    if not (0 < args.timeout <= 3600):
        raise PCRInputError(f"--timeout must be in (0, 3600] s, got {args.timeout}")
    if not args.topic.strip() or any(c.isspace() for c in args.topic):
        raise PCRInputError(f"TOPIC must be a topic name such as /diagnostics, got {args.topic!r}")
    from pcr_ros.client import echo_topic, message_json, message_yaml

    def show(msg):
        if args.json:
            print(message_json(msg))
        else:
            print(message_yaml(msg) + "---", flush=True)
        sys.stdout.flush()

    echo_topic(args.topic, once=args.once, timeout=args.timeout, on_message=show)
    return 0


def register_ros(subparsers) -> None:
    """``pcr ros send`` / ``pcr ros echo``."""
    r = subparsers.add_parser(
        "ros", help="talk to running nodes without the ros2 CLI: send one target, echo a topic"
    )
    verbs = r.add_subparsers(dest="ros_command", metavar="VERB")
    verbs.required = True
    r.pcr_commands = verbs  # like bench's: the verbs of this group
    s = verbs.add_parser(
        "send",
        help="send one stamped target to a running inverse_node and print its answer (the robot's tensions)",
        description="Waits for inverse_node's input, sends one stamped target (target_stamped, or "
        "target_pose with --orientation) and prints the tension_state that answers it (paired by "
        "stamp: not a step of the slew ramp). A refused target: the reason from the node's "
        "/diagnostics, exit code 2. The DDS domain is ROS_DOMAIN_ID's.",
    )
    s.add_argument("--target", required=True, metavar="X,Y,Z", help="platform target in m, base frame")
    s.add_argument(
        "--orientation",
        default=None,
        metavar="QX,QY,QZ,QW",
        help="platform orientation as a quaternion (sent as a pose on target_pose)",
    )
    s.add_argument("--namespace", default="", metavar="NS", help="the node's namespace (default: none)")
    s.add_argument(
        "--timeout", type=float, default=10.0, help="seconds for discovery and the answer (default 10)"
    )
    s.add_argument(
        "--frame-id", default="", help="header.frame_id (default empty: the node's frame_id is assumed)"
    )
    s.add_argument("--json", action="store_true", help="print the answer as JSON")
    s.set_defaults(func=cmd_ros_send)
    e = verbs.add_parser(
        "echo",
        help="print messages of a topic (type from the ROS graph), YAML or JSON",
        description="Prints each message of TOPIC (YAML, '---' after each; --json: one JSON object a "
        "line) until Ctrl-C, or one with --once. The type comes from the ROS graph.",
    )
    e.add_argument("topic", metavar="TOPIC", help="topic name, e.g. /diagnostics or /tension_state")
    e.add_argument("--once", action="store_true", help="print one message and exit")
    e.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the topic and its first message (default 10)",
    )
    e.add_argument("--json", action="store_true", help="JSON instead of YAML")
    e.set_defaults(func=cmd_ros_echo)


def register_jitter(bench) -> None:
    """``pcr bench jitter`` (kept a small function: the registration of this package's benches)."""
    j = bench.add_parser(
        "jitter",
        help="output gaps of inverse_node + simulator_node (separate processes) "
        "vs a bare rclpy echo node, at 200 Hz for 60 s; GC pauses, memory",
    )
    j.add_argument("--duration", type=float, default=60.0, help="seconds of targets (default 60)")
    j.add_argument("--rate", type=float, default=200.0, help="target rate, Hz (default 200)")
    j.add_argument(
        "--mode", choices=("ann", "ann+refine", "physics"), default="ann", help="inverse_node mode"
    )
    j.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    j.add_argument("--out", default=None, help="also write the JSON to this file")
    j.add_argument("--json", action="store_true", help="JSON instead of the table")
    j.set_defaults(func=cmd_bench_jitter)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "plot-run",
        help="tracking figures (top view, z, error, per-axis error) of a "
        "recorded run: rosbag2 directory / .mcap, or the trajectory node's CSV",
    )
    p.add_argument(
        "run", metavar="BAG|CSV", help="bag directory (bag_path), its .mcap file, or output_csv file"
    )
    p.add_argument(
        "--out",
        default=None,
        help="picture file (.png, .pdf, .svg) or a folder (default: beside the run, <name>_tracking.png)",
    )
    p.add_argument("--title", default=None, help="figure title (default: the run's file name)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_plot_run)

    b = bench_subparsers(subparsers).add_parser(
        "ros", help="ROS latency target -> tensions (separate process) + simulator rate"
    )
    b.add_argument(
        "--rates",
        default=None,
        help="send rates, Hz (default 100,500,1000; with --mode physics 200,500,1000)",
    )
    b.add_argument(
        "--mode",
        choices=("ann", "ann+refine", "physics"),
        default="ann",
        help="inverse_node mode (physics: no simulator part)",
    )
    b.add_argument("--duration", type=float, default=3.0, help="seconds per rate and path (default 3)")
    b.add_argument(
        "--cpu-dma-latency",
        type=int,
        default=-1,
        metavar="US",
        help="inverse_node's cpu_dma_latency_us: keep the CPUs out of idle states slower than "
        "US to leave while it runs (0: poll; needs write access to /dev/cpu_dma_latency; "
        "default -1: the system's setting)",
    )
    b.add_argument(
        "--qos-depth",
        type=int,
        default=1,
        metavar="N",
        help="inverse_node's qos_depth (default 1: latest wins, a target overwritten while the "
        "node is busy is dropped; N > 1 queues up to N)",
    )
    b.add_argument(
        "--sim-rate", type=float, default=1000.0, help="command rate for the simulator node (1000 Hz)"
    )
    b.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    b.add_argument("--json", action="store_true", help="JSON instead of the table")
    b.set_defaults(func=cmd_bench_ros)
    register_jitter(bench_subparsers(subparsers))
    register_ros(subparsers)
