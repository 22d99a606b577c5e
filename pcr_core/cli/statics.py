"""``pcr solve``, ``pcr describe``, ``pcr render``, ``pcr bench statics``, ``pcr bench convergence``.

Physics only: heavy modules are imported inside the handlers (``pcr --help`` stays fast).
"""

from __future__ import annotations

import sys

from pcr_core.bench.common import emit
from pcr_core.cli.common import (
    FIGURE_SUFFIXES,
    add_robot_arg,
    at_least,
    bench_subparsers,
    output_file,
    parse_floats,
    print_json,
    robot_from_arg,
    robot_spec_from_arg,
)
from pcr_core.errors import PCRInputError


def _robot(args):
    kwargs = {}
    if getattr(args, "max_iter", None) is not None:
        at_least("--max-iter", args.max_iter, 1)
        kwargs["max_iter"] = args.max_iter
    return robot_from_arg(args.robot, **kwargs)


def _tensions(text: str, robot):
    """The robot's tension vector from --tensions (as many values as the robot file has tendons)."""
    names = robot.tension_names
    order = ", ".join(names) if len(names) <= 12 else f"{names[0]} .. {names[-1]}"
    return parse_floats(text, robot.n_tensions, "--tensions", "N", f"values ({order})")


def _add_robot_args(p):
    add_robot_arg(p)
    p.add_argument("--json", action="store_true", help="print JSON")


# ------------------------------------------------------------------------------------ handlers
def cmd_solve(args) -> int:
    robot = _robot(args)
    eq = robot.solve(_tensions(args.tensions, robot))
    out = {
        "tensions_n": eq.tensions.tolist(),
        "preset": robot.config.name,
        "fingerprint": robot.fingerprint(),
        **eq.to_dict(),
    }
    out["position_m"] = out.pop("position")
    if args.json:
        print_json(out)
    else:
        p = eq.position
        print(f"position (m):   {p[0]: .9f} {p[1]: .9f} {p[2]: .9f}")
        print(
            "rotation:       "
            + "\n                ".join(" ".join(f"{v: .9f}" for v in row) for row in eq.rotation)
        )
        print(f"converged:      {eq.converged}")
        print(f"iterations:     {eq.iterations}")
        print(f"residual_norm:  {eq.residual_norm:.3e}")
        print(f"solve_time_s:   {eq.solve_time_s:.6f}")
    if not eq.converged:
        print(
            f"pcr: error: equilibrium did not converge in {eq.iterations} iterations "
            f"(residual {eq.residual_norm:.3g})",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_render(args) -> int:
    """Any robot file: at the equilibrium of ``--tensions`` (default: the robot's
    :func:`pcr_core.render.default_tensions`), or unloaded for a file the statics solver does not
    take yet (then ``--tensions`` is refused)."""
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.render import default_tensions, plot_robot

    out = output_file(args.out, default_name="robot.png", suffixes=FIGURE_SUFFIXES)
    spec = robot_spec_from_arg(args.robot)
    try:
        robot = ParallelRobot(spec.config)
    except PCRInputError as exc:  # a valid file the solver does not take: drawn unloaded
        if args.tensions is not None:
            raise PCRInputError(
                f"--tensions: {exc} (without --tensions, pcr render draws it unloaded)"
            ) from None
        out = plot_robot(spec.config, None, out, args.title)
        note = f"unloaded: {exc}"
        if args.json:
            print_json({"plot": str(out), "loaded": False, "note": note})
        else:
            print(f"{out}: {note}")
        return 0
    T = default_tensions(robot) if args.tensions is None else _tensions(args.tensions, robot)
    eq = robot.solve(T)
    if not eq.converged:
        shown = args.tensions or ",".join(f"{t:g}" for t in T)
        raise PCRInputError(f"no equilibrium for --tensions {shown} (not converged)")
    out = plot_robot(robot, eq, out, args.title)
    if args.json:
        print_json(
            {
                "plot": str(out),
                "loaded": True,
                "tensions_n": eq.tensions.tolist(),
                "position_m": eq.position.tolist(),
            }
        )
    else:
        print(f"{out}: platform at {(eq.position * 1e3).round(2).tolist()} mm")
    return 0


def cmd_describe(args) -> int:
    robot = _robot(args)
    d = robot.describe()
    if args.json:
        print_json(d)
        return 0
    cfg, der = d["config"], d["derived"]
    print(f"robot {cfg['name']!r}  fingerprint {d['fingerprint']}")
    for key, value in cfg.items():
        print(f"  {key:<20} {value}")
    print("derived:")
    for key, value in der.items():
        print(f"  {key:<20} {value}")
    print("tension order: " + ", ".join(d["tension_order"]))
    return 0


def cmd_bench_statics(args) -> int:
    from pcr_core.bench import statics as bench_statics

    at_least("--n", args.n, 1)
    at_least("--batch-n", args.batch_n, 1)
    if args.robot and args.peer_cmd:
        raise PCRInputError("--peer-cmd times the presets or --peer-robot: give it without --robot")
    if args.out:
        output_file(args.out)
    peer_robot = peer_tensions = None
    if args.peer_robot is not None or args.peer_tensions is not None:
        if args.peer_robot is None or args.peer_tensions is None or not args.peer_cmd:
            raise PCRInputError("--peer-robot and --peer-tensions go together, with --peer-cmd")
        config = robot_spec_from_arg(args.peer_robot).config
        names = config.tension_names
        peer_tensions = parse_floats(args.peer_tensions, len(names), "--peer-tensions", "N", "tensions")
        peer_robot = bench_statics.peer_solver(config)
    robots = [robot_from_arg(r) for r in args.robot or ()]
    robots = [(robot.config.name or r, robot) for r, robot in zip(args.robot or (), robots)]
    res = bench_statics.run_statics(
        n=args.n,
        seed=args.seed,
        batch_n=args.batch_n,
        progress=not args.no_progress,
        peer_cmd=args.peer_cmd,
        peer_robot=peer_robot,
        peer_tensions=peer_tensions,
        robots=robots,
    )
    emit(res, bench_statics.format_statics(res), args.json, args.out)
    return 0


def cmd_bench_convergence(args) -> int:
    from pcr_core.bench import statics as bench_statics

    at_least("--n", args.n, 1)
    if args.out:
        output_file(args.out)
    res = bench_statics.run_convergence(n_random=args.n, seed=args.seed, progress=not args.no_progress)
    emit(res, bench_statics.format_convergence(res), args.json, args.out)
    return 0


# ------------------------------------------------------------------------------------ register
def register(subparsers) -> None:
    p = subparsers.add_parser("solve", help="forward statics: the robot's tensions -> platform pose")
    p.add_argument(
        "--tensions",
        required=True,
        metavar="T0,...,T8",
        help="the robot's tensions in N, in its tension order (pcr describe; nine for the paper robot: "
        "leg0 t0,t1,t2, leg1 t0,t1,t2, leg2 t0,t1,t2)",
    )
    _add_robot_args(p)
    p.add_argument("--max-iter", type=int, default=None, help="Newton iteration limit (default 50)")
    p.set_defaults(func=cmd_solve)

    p = subparsers.add_parser(
        "render", help="picture of any robot (every leg, tendon and the platform) for given tensions"
    )
    p.add_argument(
        "--tensions",
        default=None,
        metavar="T0,...",
        help="the robot's tensions in N, in its tension order (default: leg 0's first tendon 6 N, on "
        "every other leg i its tendon i mod its count 2 N, the rest 0; the paper robot: "
        "6,0,0,0,2,0,0,0,2, bent towards leg 0's side)",
    )
    add_robot_arg(p)
    p.add_argument(
        "--out",
        default="out/robot.png",
        help="picture file (.png, .pdf, .svg) or a folder to write robot.png in (default out/robot.png)",
    )
    p.add_argument("--title", default="", help="figure title")
    p.add_argument("--json", action="store_true", help="print the file and the pose as JSON")
    p.set_defaults(func=cmd_render)

    p = subparsers.add_parser("describe", help="robot parameters and discretisation")
    _add_robot_args(p)
    p.set_defaults(func=cmd_describe)

    for name, func, n_default, helptext in (
        (
            "statics",
            cmd_bench_statics,
            100,
            "solve times: Newton cold/warm vs scipy fsolve, "
            "solve_batch throughput, against the speed targets",
        ),
        (
            "convergence",
            cmd_bench_convergence,
            48,
            "platform position vs strain orders and Gauss points; Bisshopp-Drucker error vs order",
        ),
    ):
        b = bench_subparsers(subparsers).add_parser(name, help=helptext)
        b.add_argument(
            "--n", type=int, default=n_default, help=f"random tension vectors (default {n_default})"
        )
        b.add_argument("--seed", type=int, default=0)
        if name == "statics":
            b.add_argument(
                "--batch-n",
                type=int,
                default=2000,
                help="configurations for the solve_batch throughput (default 2000)",
            )
            b.add_argument(
                "--robot",
                action="append",
                default=None,
                metavar="PRESET|FILE",
                help="a preset or robot file timed instead of the two presets (repeatable: the robots "
                "are timed in turn and compared with the first, e.g. three and six legs; the batch "
                "throughput is the first one's; no speed targets)",
            )
            b.add_argument(
                "--peer-cmd",
                default=None,
                metavar="CMD",
                help="an external benchmark executable timed in the same run (e.g. a "
                "local build of Till's CSG IK Cpp_5; its 'Solution rate: <Hz>' line "
                "is parsed)",
            )
            b.add_argument(
                "--peer-robot",
                default=None,
                metavar="PRESET|FILE",
                help="with --peer-cmd: time our cold solve of this robot against the peer's (e.g. "
                "config/robots/till_helical.yaml against Till's helical Cpp_2 built with --repeat K)",
            )
            b.add_argument(
                "--peer-tensions",
                default=None,
                metavar="T0,T1,...",
                help="with --peer-robot: the tensions of that cold solve, N, one per tendon (e.g. 15,0,0,0)",
            )
        b.add_argument("--json", action="store_true", help="print JSON instead of the table")
        b.add_argument("--out", metavar="FILE", help="also write the JSON to FILE")
        b.add_argument("--no-progress", action="store_true", help="no progress bars")
        b.set_defaults(func=func)
