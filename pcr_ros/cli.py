"""The ``pcr`` commands of the ROS package (entry-point group ``pcr.commands``, see setup.py):
``pcr bench ros`` (end-to-end ROS latency and simulator rate, see :mod:`pcr_ros.bench`).

rclpy is imported inside the handlers only, so ``pcr --help`` stays fast.
"""
from __future__ import annotations

import sys

from pcr_core.cli.common import bench_subparsers, print_json
from pcr_core.errors import PCRInputError


def cmd_bench_ros(args) -> int:
    try:
        rates = [float(r) for r in str(args.rates).split(",") if r.strip()]
    except ValueError:
        raise PCRInputError(f"--rates must be comma-separated numbers (Hz), got {args.rates!r}") from None
    if not rates or any(not (0 < r <= 20000) for r in rates):
        raise PCRInputError(f"--rates must be in (0, 20000] Hz, got {args.rates!r}")
    if not (0.1 <= args.duration <= 600):
        raise PCRInputError(f"--duration must be in [0.1, 600] s, got {args.duration}")
    try:
        from pcr_ros import bench
    except ImportError as exc:
        raise PCRInputError(f"pcr bench ros needs rclpy ({exc}): pip install 'pcr_ros[ros]' or "
                            "source a ROS 2 Jazzy install") from None

    def progress(row):
        if not args.json:
            med = "n/a" if row["median_ms"] is None else f"{row['median_ms']:.3f} ms"
            print(f"  {row['rate_hz']:.0f} Hz {row['path']}: median {med}, dropped {row['dropped']}",
                  file=sys.stderr, flush=True)

    try:
        res = bench.run(rates, args.duration, args.model or "", args.sim_rate, progress)
    except (RuntimeError, ValueError, FileNotFoundError) as exc:
        raise PCRInputError(str(exc)) from None
    if args.json:
        print_json(res)
    else:
        print(bench.format_table(res))
    return 0


def register(subparsers) -> None:
    b = bench_subparsers(subparsers).add_parser("ros", help="ROS latency target -> tensions (separate process) + simulator rate")
    b.add_argument("--rates", default="100,500,1000", help="send rates, Hz (default 100,500,1000)")
    b.add_argument("--duration", type=float, default=3.0, help="seconds per rate and path (default 3)")
    b.add_argument("--sim-rate", type=float, default=1000.0, help="command rate for the simulator node (1000 Hz)")
    b.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    b.add_argument("--json", action="store_true", help="JSON instead of the table")
    b.set_defaults(func=cmd_bench_ros)
