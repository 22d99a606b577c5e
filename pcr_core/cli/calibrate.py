"""``pcr calibrate plan`` (an excitation plan as trajectory_node waypoints) and ``pcr calibrate fit``
(a calibrated robot file from recordings). See docs/calibration.md.

Every input is checked before any work and nothing is written on bad input (one line, exit 2).
"""

from __future__ import annotations

import sys
from pathlib import Path

from pcr_core.cli.common import add_robot_arg, at_least, output_file, print_json, robot_from_arg
from pcr_core.errors import PCRInputError

DEFAULT_PLAN_PARAMS = "youngs_modulus,tension_bias[*],platform_mass"
#: scipy.optimize.least_squares losses (pcr_core.calibration.LOSSES)
LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")


def _start(args):
    from pcr_core.calibration_params import parse_parameters

    config = robot_from_arg(args.robot).config
    return config, parse_parameters(args.params, config)


def cmd_plan(args) -> int:
    from pcr_core.calibration_plan import plan, write_waypoints

    at_least("--n", args.n, 1)
    at_least("--candidates", args.candidates, 1)
    at_least("--workers", args.workers, 1)
    if not (args.dwell > 0 and args.rate_hz > 0):
        raise PCRInputError(f"--dwell and --rate-hz must be > 0, got {args.dwell}, {args.rate_hz}")
    out = output_file(args.out, "--out", "waypoints.csv", suffixes=(".csv",))
    config, params = _start(args)
    result = plan(
        config,
        params,
        args.n,
        n_candidates=args.candidates,
        seed=args.seed,
        orientation=not args.position_only,
        progress=not args.no_progress,
        workers=args.workers,
    )
    comment = (
        f"pcr calibrate plan --robot {args.robot} --n {args.n} --params {args.params}\n"
        f"greedy D-optimal over {result['candidates']} reachable candidates; "
        f"log det {result['log_det']:.4g}; smallest singular value {min(result['singular_values']):.4g}"
    )
    write_waypoints(out, result["targets"], args.dwell, args.rate_hz, comment)
    rows_per_target = max(1, int(-(-args.dwell * args.rate_hz // 1)))
    summary = {
        "out": str(out),
        "targets": int(len(result["targets"])),
        "rows_per_target": rows_per_target,
        "rows": int(len(result["targets"]) * rows_per_target),
        "duration_s": len(result["targets"]) * rows_per_target / args.rate_hz,
        "candidates": result["candidates"],
        "log_det": result["log_det"],
        "singular_values": result["singular_values"],
        "parameters": [p.name for p in params],
    }
    if args.json:
        print_json(summary)
    else:
        print(
            f"{summary['targets']} targets x {rows_per_target} rows ({summary['duration_s']:.0f} s at "
            f"{args.rate_hz:g} Hz) -> {out}"
        )
        print(
            "smallest singular value of the plan's scaled sensitivities: "
            f"{min(result['singular_values']):.4g}"
        )
    return 0


def cmd_fit(args) -> int:
    from pcr_core.calibration import fit, load_samples

    out = output_file(args.out, "--out", suffixes=(".yaml", ".yml"))
    stem = out.with_suffix("")
    report = output_file(args.report or f"{stem}.report.json", "--report", suffixes=(".json",))
    plots = None
    if not args.no_plots:
        plots = (
            output_file(f"{stem}_residuals.png", "--out"),
            output_file(f"{stem}_confidence.png", "--out"),
        )
    if args.f_scale is not None and not args.f_scale > 0:
        raise PCRInputError(f"--f-scale must be > 0 (residual scales), got {args.f_scale}")
    if args.rotation_length is not None and not args.rotation_length > 0:
        raise PCRInputError(f"--rotation-length must be > 0 (m), got {args.rotation_length}")
    at_least("--max-nfev", args.max_nfev, 1)
    if not 0 < args.rcond < 1:
        raise PCRInputError(f"--rcond must be in (0, 1), got {args.rcond}")
    config, params = _start(args)
    samples = load_samples(args.recordings, config.n_tensions)
    if args.position_only:
        samples.quaternion = None
    result = fit(
        config,
        params,
        samples,
        holdout=args.holdout,
        loss=args.loss,
        f_scale=args.f_scale,
        rcond=args.rcond,
        rotation_length=args.rotation_length,
        max_nfev=args.max_nfev,
        progress=not args.no_progress,
    )
    from pcr_core.calibration_report import plot_confidence, plot_residuals, write_robot_file
    from pcr_core.cli.common import write_json

    write_robot_file(out, result, args.recordings, args.loss)
    full = result.report()
    full["robot_file"] = str(out)
    full["recordings"] = [str(p) for p in args.recordings]
    if plots:
        plot_residuals(result, plots[0])
        plot_confidence(result, plots[1])
        full["figures"] = [str(p) for p in plots]
    write_json(full, report)
    if args.json:
        print_json(result.summary())
    else:
        _print_text(result, out, report, plots)
    return 0


def _print_text(result, out, report, plots) -> None:
    from pcr_core.calibration import describe_direction

    w = max(len(p.name) for p in result.params)
    for p in result.params:
        v, s = result.values[p.name], result.std[p.name]
        if v is None:
            print(
                f"{p.name:<{w}}  not identifiable from this recording "
                f"(start {result.start_values[p.name]:.6g})"
            )
        else:
            print(f"{p.name:<{w}}  {v:.6g} +- {s:.3g} {p.unit}   (start {result.start_values[p.name]:.6g})")
    by_name = {p.name: p for p in result.params}
    for d in result.weak_directions:
        print(f"weak: {describe_direction(d, by_name)}")
    print(
        f"samples: {result.samples_used} used ({result.n_fit} fitted, {result.n_holdout} held out), "
        f"{result.samples_dropped} dropped {result.dropped or ''}"
    )
    if result.validation_mm is not None:
        print(f"held-out RMS error: {result.validation_mm[0]:.4g} mm -> {result.validation_mm[1]:.4g} mm")
    print(f"fit time: {result.fit_time_s:.1f} s")
    print(f"wrote {out}, {report}" + (f", {plots[0]}, {plots[1]}" if plots else ""))
    sys.stdout.flush()


def register(subparsers) -> None:
    parser = subparsers.add_parser("calibrate", help="identify the robot model from recordings (plan | fit)")
    group = parser.add_subparsers(dest="calibrate_command", metavar="VERB")
    group.required = True
    parser.pcr_commands = group  # like bench's and ros's: the verbs of this group

    p = group.add_parser(
        "plan", help="excitation targets for identification, as a trajectory_node waypoints file"
    )
    add_robot_arg(p, help_suffix=" (the starting robot)")
    p.add_argument("--n", type=int, required=True, help="number of targets")
    p.add_argument(
        "--out", required=True, help="waypoints CSV (x,y,z rows, m), for trajectory_node waypoints_file"
    )
    p.add_argument(
        "--params",
        default=DEFAULT_PLAN_PARAMS,
        help=f"parameters to identify (default {DEFAULT_PLAN_PARAMS})",
    )
    p.add_argument(
        "--candidates", type=int, default=None, help="workspace candidates (default max(4 n, 200))"
    )
    p.add_argument("--dwell", type=float, default=0.5, help="time per target, s (default 0.5)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="trajectory_node rate_hz (default 50)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the candidates")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes for the candidates' inverse solves (default 1: inline)",
    )
    p.add_argument("--position-only", action="store_true", help="plan for position measurements only")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_plan)

    p = group.add_parser(
        "fit", help="fit robot-file parameters to recordings; write the calibrated robot file"
    )
    p.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING",
        type=Path,
        help="rosbag2 MCAP bag (folder or .mcap), .csv or .npz of settled samples",
    )
    add_robot_arg(p, help_suffix=" (the starting robot)")
    p.add_argument(
        "--params",
        required=True,
        metavar="LIST",
        help="comma-separated robot-file names: name (shared), name[*] (per leg / tendon), name[i]",
    )
    p.add_argument("--out", required=True, help="calibrated robot file (.yaml)")
    p.add_argument("--report", default=None, help="JSON report (default OUT stem + .report.json)")
    p.add_argument(
        "--no-plots",
        action="store_true",
        help="no figures (default: OUT stem + _residuals.png, _confidence.png)",
    )
    p.add_argument(
        "--holdout",
        type=float,
        default=0.2,
        help="held-out fraction of each recording, by time (default 0.2)",
    )
    p.add_argument("--loss", default="huber", choices=LOSSES, help="robust loss (default huber)")
    p.add_argument(
        "--f-scale",
        type=float,
        default=None,
        help="robust loss scale in residual scales (each kind of row's MAD scale; default 3)",
    )
    p.add_argument(
        "--rcond", type=float, default=1e-6, help="relative singular value of an exact null direction"
    )
    p.add_argument(
        "--rotation-length",
        type=float,
        default=None,
        help="m: an orientation error counts as its displacement at this radius (default platform radius)",
    )
    p.add_argument("--position-only", action="store_true", help="ignore measured orientations")
    p.add_argument("--max-nfev", type=int, default=50, help="least_squares evaluations per pass (default 50)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_fit)
