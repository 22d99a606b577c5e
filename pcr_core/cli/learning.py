"""``pcr generate``, ``pcr train``, ``pcr evaluate``, ``pcr inverse``, ``pcr bench ann``.

No torch at import time: ``pcr train`` imports it inside its handler; the other commands never do.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from pcr_core.cli.common import (
    add_robot_arg,
    at_least,
    bench_subparsers,
    output_dir,
    output_file,
    parse_floats,
    print_json,
    robot_from_arg,
    robot_spec_from_arg,
)
from pcr_core.errors import PCRInputError

DEFAULT_DATA = "data/paper"


def _target(text: str) -> np.ndarray:
    """``--target x,y,z`` in metres; values a robot of ~0.3 m cannot mean get a units hint."""
    target = np.asarray(parse_floats(text, 3, "--target", "m", "coordinates x,y,z"))
    if np.max(np.abs(target)) > 2.0:
        # math.hypot: no overflow warning for a huge finite coordinate (1e308), just inf
        message = (
            f"--target is in metres (base frame); {text} would be {math.hypot(*target.tolist()):.3g} m "
            "from the base, far beyond the robot (legs of about 0.3 m)"
        )
        if np.max(np.abs(target)) <= 2000.0:  # plausible as millimetres: say how to write it in metres
            message += f". Millimetres? Then write --target {','.join(f'{v / 1e3:g}' for v in target)}"
        raise PCRInputError(message)
    return target


def _torch_or_exit() -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise PCRInputError(
            "pcr train needs PyTorch, which this install left out: pip install torch==2.13.0 (CPU; "
            f"or pip install '{_distribution()}[train]', or rosdep key python3-torch in a ROS workspace, "
            "or ./run.sh setup in a clone)"
        ) from None


def _distribution() -> str:
    """Name of the installed distribution that ships pcr_core (for the extra's install hint)."""
    from importlib.metadata import packages_distributions

    names = packages_distributions().get("pcr_core") or []
    return names[0] if names else "."


# ------------------------------------------------------------------------------------- generate
def cmd_generate(args) -> int:
    from pcr_core.dataset import generate_dataset

    at_least("--n", args.n, 1)
    at_least("--chunk-size", args.chunk_size, 1)
    at_least("--workers", args.workers, 1)
    out = output_dir(args.out)
    new = None  # the topmost folder this run creates: removed again if the run fails before any chunk
    if not out.exists():
        new = out
        while not new.parent.exists():
            new = new.parent
    from pcr_core.closed_chain import ParallelRobot

    spec = robot_spec_from_arg(args.robot)
    robot = ParallelRobot(spec.config)
    try:
        s = _generate(generate_dataset, args, robot, spec.record() if spec.text is not None else None)
    except BaseException:
        if new is not None and new.exists():
            _remove_unstarted_dataset(out, new)
        raise
    if args.json:
        print_json(s.to_dict())
    else:
        print(
            f"{s.n} samples in {s.out}: {s.n_converged} converged, {s.n_nonconverged} non-converged "
            f"(kept, flagged)"
        )
        print(
            f"{s.n_chunks} chunks: {s.chunks_computed} computed, {s.chunks_reused} reused; "
            f"{s.wall_time_s:.1f} s on {s.executor} ({s.workers or '-'} workers)"
        )
        print(f"fingerprint {s.fingerprint}")
    return 0


def _generate(generate_dataset, args, robot, source=None):
    return generate_dataset(
        args.out,
        n=args.n,
        seed=args.seed,
        robot=robot,
        preset=args.robot,
        chunk_size=args.chunk_size,
        workers=args.workers,
        scheduler=args.scheduler,
        mode=args.mode,
        progress=not args.no_progress,
        source=source,
    )


def _remove_unstarted_dataset(out, new) -> None:
    """After a failed run in folders it created (``new`` holds ``out``): if no chunk was written,
    remove the run's manifest (it lists no chunk) and the empty folders; anything else stays."""
    import json
    import os

    if any(out.glob("chunks/*")):
        return
    manifest = out / "manifest.json"
    try:
        if manifest.is_file() and not json.loads(manifest.read_text()).get("chunks"):
            manifest.unlink()
    except (OSError, ValueError):
        return
    for folder, _, _ in sorted(os.walk(new), key=lambda w: -len(w[0])):
        try:
            os.rmdir(folder)
        except OSError:  # not empty: kept
            pass


# ---------------------------------------------------------------------------------------- train
def cmd_train(args) -> int:
    from pcr_core.dataset_file import load_dataset
    from pcr_core.learning.architecture import Architecture
    from pcr_core.learning.split import parse_fractions
    from pcr_core.learning.training import TrainConfig, train_from_dataset

    _torch_or_exit()
    at_least("--epochs", args.epochs, 1)
    at_least("--patience", args.patience, 1)
    at_least("--batch-size", args.batch_size, 1)
    if args.margin is not None and not (math.isfinite(args.margin) and args.margin >= 0):
        raise PCRInputError(f"--margin must be a finite distance >= 0 (m), got {args.margin}")
    if str(args.out).endswith(".npz"):
        output_file(args.out)
    else:
        output_dir(args.out)
    arch = Architecture.parse(args.hidden, args.activations)
    cfg = TrainConfig(
        seed=args.seed,
        architecture=arch,
        fractions=parse_fractions(args.split),
        max_epochs=args.epochs,
        patience=args.patience,
        learning_rate=args.lr,
        batch_size=args.batch_size,
        weight_decay=args.weight_decay,
    )
    ds = load_dataset(args.dataset)
    if args.robot is not None:
        robot = robot_from_arg(args.robot)
        if robot.fingerprint() != ds.robot_fingerprint:
            name = ds.metadata.get("robot", {}).get("config", {}).get("name", "?")
            raise PCRInputError(
                f"dataset {args.dataset} was generated for robot {name!r} (fingerprint "
                f"{ds.robot_fingerprint[:12]}), not for --robot {args.robot} ({robot.config.name!r}, "
                f"fingerprint {robot.fingerprint()[:12]}): pcr generate --robot {args.robot} makes one"
            )
    res, meta, path = train_from_dataset(
        ds, cfg, out=args.out, progress=not args.no_progress, workspace_margin=args.margin
    )
    out = {
        "model": str(path),
        "architecture": meta["architecture_text"],
        "robot": meta["robot"]["config"].get("name"),
        "n_outputs": meta["architecture"]["n_outputs"],
        "best_val_mse_n2": res.best_val_mse,
        "best_epoch": res.best_epoch,
        "epochs_run": res.epochs_run,
        "val_mse_predict_mean_baseline_n2": meta["metrics"]["val_mse_predict_mean_baseline_n2"],
        "split_sizes": res.split.sizes(),
        "n_nonconverged_excluded": meta["dataset"]["n_nonconverged"],
        "wall_time_s": res.wall_time_s,
    }
    baseline = out["val_mse_predict_mean_baseline_n2"]
    if not res.best_val_mse < baseline:
        print(
            f"pcr: warning: the trained model ({res.best_val_mse:.4g} N^2) is no better than predicting the "
            f"mean tensions ({baseline:.4g} N^2) on the validation split: more data, epochs or another "
            "architecture are needed",
            file=sys.stderr,
        )
    if args.json:
        print_json(out)
    else:
        print(f"model {out['model']} ({out['architecture']})")
        from pcr_core.paper import PAPER
        from pcr_core.tension_vector import TENSION_NAMES

        paper = tuple(meta["robot"].get("describe", {}).get("tension_order", ())) == TENSION_NAMES
        print(
            f"best validation MSE {res.best_val_mse:.5g} N^2 at epoch {res.best_epoch} "
            + (f"(paper: {PAPER['val_mse_n2']} at epoch {PAPER['best_epoch']}); " if paper else "")
            + f"predict-the-mean baseline {out['val_mse_predict_mean_baseline_n2']:.4g} N^2"
        )
        print(
            f"split {out['split_sizes']}; {out['n_nonconverged_excluded']} non-converged samples excluded; "
            f"{res.epochs_run} epochs in {res.wall_time_s:.1f} s"
        )
    return 0


# ------------------------------------------------------------------------------------- evaluate
def _model_robot(model, spec):
    """The robot of an ANN command: the model's (rebuilt from its record); with ``--robot`` given, that
    robot, refused in one line (ModelMismatchError) unless the model was trained for it."""
    if spec is None:
        return model.make_robot()
    robot = robot_from_arg(spec)
    model.check_robot(robot)
    return robot


def cmd_evaluate(args) -> int:
    from pathlib import Path

    from pcr_core.dataset_file import load_dataset
    from pcr_core.learning.evaluation import evaluate_model
    from pcr_core.learning.model import InverseModel
    from pcr_core.learning.plots import evaluation_plots
    from pcr_core.learning.report import markdown_report, write_reports

    at_least("--fresh", args.fresh, 1)
    at_least("--timing-samples", args.timing_samples, 1)
    at_least("--batch", args.batch, 1)
    output_dir(args.out)
    if args.plots_out and not args.no_plots:
        output_dir(args.plots_out, "--plots-out")
    model = InverseModel.load(args.model)
    robot = _model_robot(model, args.robot)
    ds = None
    data = args.data
    if data is None:
        stored = model.metadata.get("dataset", {}).get("path")
        if stored and Path(stored, "manifest.json").exists():
            data = stored
    if data is not None:
        ds = load_dataset(data)
        if ds.robot_fingerprint != model.robot_fingerprint:
            name = ds.metadata.get("robot", {}).get("config", {}).get("name", "?")
            raise PCRInputError(
                f"--data {data} was generated for robot {name!r} (fingerprint {ds.robot_fingerprint[:12]}), "
                f"the model {model.path} for {model.robot_summary()}"
            )
    report, arrays = evaluate_model(
        model,
        robot,
        ds,
        n_fresh=args.fresh,
        seed=args.seed,
        timing_samples=args.timing_samples,
        batch_n=args.batch,
        progress=not args.no_progress,
    )
    plots = {} if args.no_plots else evaluation_plots(report, arrays, args.plots_out or args.out)
    files = write_reports(report, plots, args.out)
    if args.json:
        slim = {k: v for k, v in report.items() if k != "history"}
        slim["files"] = {**files, "plots": plots}
        print_json(slim)
    else:
        print(markdown_report(report), end="")
        if ds is None:
            print("\n(no dataset given/found: test-split metrics skipped; pass --data DIR)")
        print(
            f"\nreports: {files['json']}, {files['markdown']}; {len(plots)} plots in "
            f"{args.plots_out or args.out}"
        )
    return 0


# -------------------------------------------------------------------------------------- inverse
def cmd_inverse(args) -> int:
    """Through the inverse facade (pcr_core.inverse_modes), as inverse_node: same modes, same
    refusals (outside the model's training workspace in mode ann, outside the reachable workspace
    in the physics modes)."""
    from pcr_core.inverse_modes import InverseSolver, Unreachable
    from pcr_core.learning.model import InverseModel

    target = _target(args.target)
    model = None if args.mode == "physics" else InverseModel.load(args.model)
    robot = robot_from_arg(args.robot) if model is None else _model_robot(model, args.robot)
    out = {"mode": args.mode, "target_m": target.tolist()}
    if model is not None:
        out["model"] = str(model.path)
    if args.mode == "ann" and args.allow_outside:  # extrapolation on request, flagged
        tensions, info = model.predict(target, return_info=True, outside="allow")
        out.update(
            tensions_n=tensions.tolist(),
            in_workspace=bool(info["in_workspace"]),
            clipped=bool(info["clipped"]),
        )
    else:
        try:
            answer = InverseSolver(args.mode, model=model, robot=robot).solve(target)
        except Unreachable as exc:
            raise PCRInputError(f"{exc.reason} (mode {args.mode})") from None
        out.update(
            tensions_n=answer.tensions.tolist(),
            reachable=bool(answer.reachable),
            solve_time_s=answer.solve_time_s,
        )
        if args.mode == "ann":
            out["in_workspace"] = True
        res = answer.result
        if res is not None:
            out.update(
                position_m=np.asarray(res.position).tolist(),
                rotation=np.asarray(res.rotation).tolist(),
                error_mm=float(res.error) * 1e3,
                error_pct_leg=float(res.error) / robot.leg_length * 100,
                converged=bool(res.converged),
            )
    if args.check and "position_m" not in out:
        eq = robot.solve(out["tensions_n"])
        err = float(np.linalg.norm(np.asarray(eq.position) - target))
        out.update(
            position_m=np.asarray(eq.position).tolist(),
            rotation=np.asarray(eq.rotation).tolist(),
            error_mm=err * 1e3,
            error_pct_leg=err / robot.leg_length * 100,
            converged=bool(eq.converged),
        )
    if args.json:
        print_json(out)
    else:
        print("tensions (N): " + " ".join(f"{t:.4f}" for t in out["tensions_n"]))
        if "in_workspace" in out and not out["in_workspace"]:
            print("warning: target outside the training workspace (extrapolated, --allow-outside)")
        if "position_m" in out:
            p = out["position_m"]
            print(
                f"re-simulated position (m): {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}; "
                f"error {out['error_mm']:.3f} mm" + ("" if out.get("converged", True) else " (NOT converged)")
            )
    return 0


# ---------------------------------------------------------------------------------------- bench
def cmd_bench_ann(args) -> int:
    from pcr_core.bench.ann import bench_ann, format_table
    from pcr_core.learning.model import InverseModel

    at_least("--single", args.single, 1)
    at_least("--batch", args.batch, 1)
    at_least("--physics", args.physics, 1)
    model = InverseModel.load(args.model)
    robot = _model_robot(model, args.robot)
    res = bench_ann(model, robot, n_single=args.single, n_batch=args.batch, n_physics=args.physics)
    if args.json:
        print_json(res)
    else:
        print(format_table(res))
    return 0


# ------------------------------------------------------------------------------------- register
def register(subparsers) -> None:
    from pcr_core.inverse_modes import INVERSE_MODES

    g = subparsers.add_parser(
        "generate", help="forward dataset: random tensions -> physics -> platform pose (any robot file)"
    )
    g.add_argument("--n", type=int, default=2000, help="number of samples (default 2000, as the paper)")
    g.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    g.add_argument(
        "--out",
        default=DEFAULT_DATA,
        help=f"output directory (default {DEFAULT_DATA}); re-running the same command resumes",
    )
    add_robot_arg(g)
    g.add_argument("--chunk-size", type=int, default=250, help="samples per chunk file (default 250)")
    g.add_argument(
        "--workers", type=int, default=None, help="local worker processes, >= 1 (default: all cores)"
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask distributed scheduler address (e.g. tcp://host:8786) instead of local processes",
    )
    g.add_argument(
        "--mode",
        choices=("paper", "inverse"),
        default="paper",
        help="paper: uniform random tensions; "
        "inverse: targets in the workspace labelled by the physics inverse",
    )
    g.add_argument("--json", action="store_true", help="print the summary as JSON")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.set_defaults(func=cmd_generate)

    t = subparsers.add_parser(
        "train", help="train the inverse ANN (x, y, z) -> the dataset robot's tensions (nine for the paper's)"
    )
    t.add_argument("dataset", help="dataset directory from `pcr generate`")
    add_robot_arg(
        t,
        default=None,
        help_suffix="; default the dataset's robot (the network's output size is its number of tendons); "
        "a dataset of another robot is refused",
    )
    t.add_argument("--out", default="out/model", help="model directory or .npz file (default out/model)")
    t.add_argument("--seed", type=int, default=0, help="split + initialisation + shuffling seed (default 0)")
    t.add_argument(
        "--hidden", default="40,30,20,9", help="hidden layer widths (default the paper's 40,30,20,9)"
    )
    t.add_argument(
        "--activations",
        default=None,
        help="one per hidden layer: relu|sigmoid|tanh|identity (default relu,...,relu,sigmoid)",
    )
    t.add_argument("--epochs", type=int, default=2000, help="maximum epochs (default 2000)")
    t.add_argument("--patience", type=int, default=100, help="early-stopping patience, epochs (default 100)")
    t.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    t.add_argument("--batch-size", type=int, default=32, help="mini-batch size (default 32)")
    t.add_argument("--weight-decay", type=float, default=0.0, help="Adam weight decay (default 0)")
    t.add_argument(
        "--split", default="0.7,0.15,0.15", help="train,val,test fractions (default 0.7,0.15,0.15)"
    )
    t.add_argument("--margin", type=float, default=None, help="workspace hull margin, m (default 0.0005)")
    t.add_argument("--json", action="store_true")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=cmd_train)

    e = subparsers.add_parser("evaluate", help="evaluate an inverse model against the physics (+ plots)")
    e.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    e.add_argument(
        "--data",
        default=None,
        help="the training dataset (test split); default: the path stored in the model, if present",
    )
    add_robot_arg(
        e, default=None, help_suffix="; default the model's robot (a robot it was not trained for is refused)"
    )
    e.add_argument("--fresh", type=int, default=500, help="fresh random targets, >= 1 (default 500)")
    e.add_argument("--seed", type=int, default=12345, help="seed of the fresh targets (default 12345)")
    e.add_argument("--timing-samples", type=int, default=100, help="samples for the paper-style timing (100)")
    e.add_argument("--batch", type=int, default=1_000_000, help="batch size for the throughput (default 1e6)")
    e.add_argument("--out", default="out/evaluation", help="report + plot directory (default out/evaluation)")
    e.add_argument("--plots-out", default=None, help="directory for the PNGs (default: --out)")
    e.add_argument("--no-plots", action="store_true")
    e.add_argument("--json", action="store_true")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=cmd_evaluate)

    i = subparsers.add_parser("inverse", help="the robot's tensions (N) for a platform target x,y,z (m)")
    i.add_argument(
        "--target",
        required=True,
        metavar="X,Y,Z",
        help="platform target in m, base frame (e.g. 0.005,0,0.297 or -0.004,0,0.297)",
    )
    i.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    i.add_argument(
        "--mode",
        choices=INVERSE_MODES,
        default="ann",
        help="ann: the network (default); physics: the physics inverse; ann+refine: physics "
        "started from the network's answer. Targets outside the workspace are refused "
        "(the network's training workspace for ann, the robot's reachable one otherwise)",
    )
    add_robot_arg(
        i,
        default=None,
        help_suffix="; mode physics: default accurate; the ANN modes: default the model's robot, and "
        "a robot the model was not trained for is refused",
    )
    i.add_argument("--check", action="store_true", help="re-simulate the tensions; print position + error")
    i.add_argument(
        "--allow-outside",
        action="store_true",
        help="mode ann: predict even outside the training workspace (extrapolated, flagged)",
    )
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_inverse)

    b = bench_subparsers(subparsers).add_parser(
        "ann", help="ANN latency / throughput vs warm physics (same run)"
    )
    b.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    add_robot_arg(
        b,
        default=None,
        help_suffix="; the robot of the warm physics baseline: default the model's robot (a robot the "
        "model was not trained for is refused)",
    )
    b.add_argument("--single", type=int, default=20000, help="single-query calls (default 20000)")
    b.add_argument("--batch", type=int, default=1_000_000, help="batch size (default 1e6)")
    b.add_argument("--physics", type=int, default=50, help="warm physics solves (default 50)")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench_ann)
