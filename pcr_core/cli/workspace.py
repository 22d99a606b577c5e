"""``pcr workspace``: the reachable platform workspace (hull, volume, plots)."""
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
