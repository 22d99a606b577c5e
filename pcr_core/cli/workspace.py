"""``pcr workspace`` (the reachable platform workspace: hull, volume, plots) and ``pcr bench inverse``."""

from __future__ import annotations

from pcr_core.bench.common import emit
from pcr_core.cli.common import (
    add_robot_arg,
    at_least,
    bench_subparsers,
    output_dir,
    output_file,
    print_json,
    robot_from_arg,
    write_atomically,
    write_json,
)
from pcr_core.errors import PCRInputError


def register(sub) -> None:
    p = sub.add_parser("workspace", help="compute, save and plot the reachable platform workspace")
    add_robot_arg(p)
    p.add_argument("--out", default="out/workspace", help="output folder (workspace.npz, .png, .json)")
    p.add_argument("--n-directions", type=int, default=400, help="support directions (default 400)")
    p.add_argument("--n-random", type=int, default=4000, help="random tension samples (default 4000)")
    p.add_argument(
        "--min-tension",
        type=float,
        default=None,
        help="lower tension bound of the box in N (default: the inverse's pretension, 0.5)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--orientation",
        action="store_true",
        help="also the reachable tilt range about x and y at a few held positions (pose targets: six "
        "tensions or more; tilt_range.json, tilt_range.png); the tilt over the workspace "
        "(tilt_over_workspace) is always reported",
    )
    p.set_defaults(func=run)
    b = bench_subparsers(sub).add_parser(
        "inverse", help="physics / ANN / ANN+refine inverse: accuracy and latency"
    )
    add_robot_arg(b)
    b.add_argument(
        "--model",
        action="append",
        default=[],
        help="ANN model to include (repeatable; 'default' = the shipped model)",
    )
    b.add_argument("--n", type=int, default=50, help="fresh targets (default 50)")
    b.add_argument("--track-points", type=int, default=200, help="points of the tracking circle")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", action="store_true")
    b.add_argument("--out", help="also write the JSON result to this file")
    b.set_defaults(func=bench_inverse)


def bench_inverse(args) -> int:
    from pcr_core.bench import inverse as bench

    at_least("--n", args.n, 1)
    at_least("--track-points", args.track_points, 2)
    if args.out:
        output_file(args.out)
    robot = robot_from_arg(args.robot)
    models = [None if m == "default" else m for m in args.model]
    result = bench.run(robot, models, args.n, args.seed, args.track_points)
    emit(result, bench.table(result), args.json, args.out)
    return 0


def run(args) -> int:
    from scipy.spatial import QhullError

    from pcr_core.workspace import DEFAULT_MIN_TENSION, compute_workspace, plot_workspace

    at_least("--n-directions", args.n_directions, 4)
    at_least("--n-random", args.n_random, 0)
    out = output_dir(args.out)
    robot = robot_from_arg(args.robot)
    min_t = DEFAULT_MIN_TENSION if args.min_tension is None else args.min_tension
    t_lo, t_hi = float(robot.tension_bounds[0].max()), float(robot.tension_bounds[1].min())
    if args.orientation:
        from pcr_core.inverse import check_actuation

        check_actuation(robot, pose=True, what="--orientation (the tilt range)")
    if not (t_lo <= min_t < t_hi):  # also refuses NaN
        raise PCRInputError(
            f"--min-tension must be in [{t_lo:g}, {t_hi:g}) N (within every tendon's tension range), "
            f"got {min_t:g}"
        )
    try:
        ws = compute_workspace(
            robot,
            args.n_directions,
            args.n_random,
            args.seed,
            min_t,
            progress=not (args.json or args.no_progress),
        )
    except QhullError:
        raise PCRInputError(
            f"--min-tension {min_t:g} N leaves too narrow a tension box "
            f"([{min_t:g}, {t_hi:g}] N) for a three-dimensional workspace"
        ) from None
    npz = write_atomically(out / "workspace.npz", ws.save)
    png = plot_workspace(ws, out / "workspace.png")
    lo, hi = ws.bounds
    summary = {
        "volume_mm3": ws.volume * 1e9,
        "min_mm": (lo * 1e3).tolist(),
        "max_mm": (hi * 1e3).tolist(),
        "hull_vertices": int(len(ws.hull.vertices)),
        "samples": int(len(ws.points)),
        "fingerprint": ws.fingerprint,
        "files": {"workspace": str(npz), "plot": str(png)},
        **ws.metadata,
    }
    if not args.orientation:  # a pose at a held position: --orientation (six tensions or more)
        summary["tilt_range_note"] = (
            "tilt at a held position: --orientation"
            if robot.n_tensions >= 6
            else f"no tilt at a held position: {robot.n_tensions} tensions take position targets only"
        )
    if args.orientation:
        from pcr_core.workspace import default_tilt_positions, plot_tilt_range, tilt_range

        rows = tilt_range(robot, default_tilt_positions(robot, ws))
        write_json(rows, out / "tilt_range.json")
        summary["tilt_range"] = rows
        summary["files"].update(
            tilt_range=str(out / "tilt_range.json"),
            tilt_plot=str(plot_tilt_range(rows, out / "tilt_range.png")),
        )
    write_json(summary, out / "workspace.json")
    if args.json:
        print_json(summary)
    else:
        print(
            f"reachable workspace ({summary['samples']} equilibria, {summary['hull_vertices']} hull "
            "vertices, "
            f"tensions in [{ws.metadata['tension_box_n'][0]}, {ws.metadata['tension_box_n'][1]}] N)"
        )
        for axis, a, b in zip("xyz", summary["min_mm"], summary["max_mm"]):
            print(f"  {axis}: {a:9.3f} .. {b:9.3f} mm")
        print(f"  volume: {summary['volume_mm3']:.1f} mm^3")
        tw = ws.metadata["tilt_over_workspace"]
        print(
            "  platform tilt over the workspace (as it moves): about x "
            f"{tw['about_x_deg'][0]:+.2f} .. {tw['about_x_deg'][1]:+.2f} deg, about y "
            f"{tw['about_y_deg'][0]:+.2f} .. {tw['about_y_deg'][1]:+.2f} deg"
        )
        for r in summary.get("tilt_range", []):
            p = ", ".join(f"{v * 1e3:.1f}" for v in r["position_m"])
            if r["reference"] == "unreachable":
                rng = "position unreachable"
            else:
                rng = f"{r['min_deg']:+.2f} .. {r['max_deg']:+.2f} deg"
                if r["max_deg"] - r["min_deg"] < 0.01:
                    rng += " (none: at a held position its orientation follows its position)"
                if r["reference"] != "level":
                    ref = ", ".join(f"{v:+.2f}" for v in r["reference_tilt_deg"])
                    rng += f" about its least-effort tilt ({ref}) deg (the level pose is unreachable)"
            print(f"  tilt about {r['axis']} at ({p}) mm, position held: {rng}")
        if "tilt_range_note" in summary:
            print(f"  {summary['tilt_range_note']}")
        print(f"  saved {npz}, {png}")
    return 0
