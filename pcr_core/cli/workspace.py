"""``pcr workspace`` (the reachable platform workspace: hull, volume, plots) and ``pcr bench inverse``."""
from __future__ import annotations

import json
from pathlib import Path


def register(sub, bench_sub) -> None:
    p = sub.add_parser("workspace", help="compute, save and plot the reachable platform workspace")
    p.add_argument("--preset", default="accurate", help="robot preset (default: accurate)")
    p.add_argument("--config", help="robot configuration file (YAML/JSON); overrides --preset")
    p.add_argument("--out", default="out/workspace", help="output folder (workspace.npz, .png, .json)")
    p.add_argument("--n-directions", type=int, default=400, help="support directions (default 400)")
    p.add_argument("--n-random", type=int, default=4000, help="random tension samples (default 4000)")
    p.add_argument("--min-tension", type=float, default=None,
                   help="lower tension bound of the box in N (default: the inverse's pretension, 0.5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)
    b = bench_sub.add_parser("inverse", help="physics / ANN / ANN+refine inverse: accuracy and latency")
    b.add_argument("--preset", default="accurate")
    b.add_argument("--model", action="append", default=[],
                   help="ANN model to include (repeatable; 'default' = the shipped model)")
    b.add_argument("--n", type=int, default=50, help="fresh targets (default 50)")
    b.add_argument("--track-points", type=int, default=200, help="points of the tracking circle")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", action="store_true")
    b.add_argument("--out", help="also write the JSON result to this file")
    b.set_defaults(func=bench_inverse)


def bench_inverse(args) -> int:
    from pcr_core import bench_inverse as bench
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.errors import PCRInputError

    if args.n < 1 or args.track_points < 2:
        raise PCRInputError("--n must be >= 1 and --track-points >= 2")
    robot = ParallelRobot.from_preset(args.preset)
    models = [None if m == "default" else m for m in args.model]
    result = bench.run(robot, models, args.n, args.seed, args.track_points)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2) if args.json else bench.table(result))
    return 0


def run(args) -> int:
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.errors import PCRInputError
    from pcr_core.workspace import DEFAULT_MIN_TENSION, compute_workspace, plot_workspace

    if args.n_directions < 4 or args.n_random < 0:
        raise PCRInputError("--n-directions must be >= 4 and --n-random >= 0")
    robot = ParallelRobot.from_file(args.config) if args.config else ParallelRobot.from_preset(args.preset)
    min_t = DEFAULT_MIN_TENSION if args.min_tension is None else args.min_tension
    ws = compute_workspace(robot, args.n_directions, args.n_random, args.seed, min_t,
                           progress=not args.json)
    out = Path(args.out)
    npz = ws.save(out / "workspace.npz")
    png = plot_workspace(ws, out / "workspace.png")
    lo, hi = ws.bounds
    summary = {"volume_mm3": ws.volume * 1e9, "min_mm": (lo * 1e3).tolist(), "max_mm": (hi * 1e3).tolist(),
               "hull_vertices": int(len(ws.hull.vertices)), "samples": int(len(ws.points)),
               "fingerprint": ws.fingerprint, "files": {"workspace": str(npz), "plot": str(png)},
               **ws.metadata}
    (out / "workspace.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"reachable workspace ({summary['samples']} equilibria, {summary['hull_vertices']} hull vertices, "
              f"tensions in [{ws.metadata['tension_box_N'][0]}, {ws.metadata['tension_box_N'][1]}] N)")
        for axis, a, b in zip("xyz", summary["min_mm"], summary["max_mm"]):
            print(f"  {axis}: {a:9.3f} .. {b:9.3f} mm")
        print(f"  volume: {summary['volume_mm3']:.1f} mm^3")
        print(f"  saved {npz}, {png}")
    return 0
