"""``pcr bench closed-loop``: closed-loop tracking against a plant that is the model and one that is not.

Each run starts the three installed nodes in separate processes (trajectory_node -> inverse_node ->
simulator_node -> back, over DDS on a private domain): the simulator is the nominal plant (the model's
own robot) or ``config/plant_mismatch.yaml`` (E +20 %, gravity with a 50 g platform, 30 ms actuator
lag, 0.5 N bias on two tendons); the inverse runs one of ``CONTROLLERS`` (ANN or physics, with or
without the integral correction, and the next step a controls engineer adds: a velocity feed-forward
that leads the target by the loop's lag); the path is the 10 mm circle (4 s period) or the tilt circle
(position fixed, the platform normal on a 1 degree cone). Reported per run, from trajectory_node's
summary: position RMS / max against the latest setpoint (what a user sees, transport lag included) and
stamp-paired (against the setpoint that produced each measurement), orientation RMS / max (deg) the
same two ways, and the load average. Plots: tracking error over time per plant and path.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from pcr_core.machine import machine_info
from pcr_ros.bench.harness import NodeProcess, Probe, random_domain_id

#: inverse_node parameters of each controller
CONTROLLERS = {
    "ann": dict(mode="ann", feedback_enabled=False),
    "ann+integral": dict(mode="ann", feedback_enabled=True),
    "physics": dict(mode="physics", feedback_enabled=False),
    "physics+integral": dict(mode="physics", feedback_enabled=True),
    "physics+integral+ff": dict(mode="physics", feedback_enabled=True, feedforward_time=0.04),
    "ann+integral+ff": dict(mode="ann", feedback_enabled=True, feedforward_time=0.04),
}
DEFAULT_CONTROLLERS = (
    "ann",
    "ann+integral",
    "physics",
    "physics+integral",
    "ann+integral+ff",
    "physics+integral+ff",
)
#: trajectory_node parameters of each path
PATHS = {
    "circle": dict(shape="circle", size=0.01, period=4.0),
    "tilt_circle": dict(shape="tilt_circle", tilt_deg=1.0, period=4.0),
}
#: solve budget (s) that lets the first (cold) physics solve finish on a loaded 2-core machine
MAX_SOLVE_TIME_S = 0.5
#: hold the first setpoint this long before the cycles (the loop, and the integrator, settle), s
SETTLE_S = 2.0
#: goal of issue 10 on the mismatched plant, circle, with the integral correction (position RMS, m)
GOAL_RMS_M = 0.3e-3


def plant_file(name: str) -> str:
    """'' for the nominal plant, else the plant file (installed share/pcr_ros/config, or the source tree)."""
    if name == "nominal":
        return ""
    if name != "mismatch":
        p = Path(name)
        if not p.is_file():
            raise ValueError(f"plant {name!r}: not 'nominal', 'mismatch' or a plant file")
        return str(p.resolve())
    candidates = [Path(__file__).resolve().parents[2] / "config" / "plant_mismatch.yaml"]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("pcr_ros")) / "config" / "plant_mismatch.yaml")
    except Exception:  # not in the ament index: the source tree copy
        pass
    for c in candidates:
        if c.is_file():
            return str(c)
    raise FileNotFoundError("config/plant_mismatch.yaml not found (source tree or share/pcr_ros/config)")


def _summary(log: str) -> dict | None:
    """The trajectory_node's 'summary {json}' line."""
    for line in reversed(log.splitlines()):
        i = line.find("summary {")
        if i >= 0:
            try:
                return json.loads(line[i + len("summary ") :])
            except json.JSONDecodeError:
                return None
    return None


def run_one(
    probe: Probe,
    plant: str,
    path: str,
    controller: str,
    out: Path,
    cycles: int = 3,
    rate_hz: float = 50.0,
    model_path: str = "",
    timeout_s: float = 180.0,
) -> dict:
    """One closed-loop run; returns the trajectory summary with the run's settings."""
    domain = probe.context.get_domain_id()
    tag = f"{plant}_{path}_{controller}".replace("+", "_")
    ns = "/cl_" + tag
    csv = out / f"{tag}.csv"
    inv = NodeProcess(
        "inverse_node",
        domain,
        {"model_path": model_path, "max_solve_time": MAX_SOLVE_TIME_S, **CONTROLLERS[controller]},
        namespace=ns,
    )
    sim = NodeProcess(
        "simulator_node", domain, {"robot": plant_file(plant), "marker_rate_hz": 0.0}, namespace=ns
    )
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            **PATHS[path],
            "cycles": cycles,
            "rate_hz": rate_hz,
            "settle_time": SETTLE_S,
            "output_csv": str(csv),
            "model_path": model_path,
        },
        namespace=ns,
    )
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    try:
        done = probe.spin_until(lambda: not traj.alive, timeout_s)
    finally:
        logs = {}
        for name, node in (("trajectory", traj), ("inverse", inv), ("simulator", sim)):
            node.stop()
            logs[name] = node.log
            (out / f"{tag}_{name}.log").write_text(logs[name])
    s = _summary(logs["trajectory"]) or {}
    if csv.is_file():
        s.update(_last_cycle(csv))
    s.update(
        plant=plant,
        path=path,
        controller=controller,
        ok=bool(done and traj.proc.returncode == 0 and s),
        wall_s=time.monotonic() - t0,
        load_average_1min=load,
        csv=str(csv) if csv.is_file() else None,
    )
    if not s["ok"]:
        s["log_tail"] = {k: "\n".join(v.splitlines()[-15:]) for k, v in logs.items()}
    return s


def _last_cycle(csv: Path) -> dict:
    """Position RMS of the last cycle (the loop's steady state, start-up transient excluded), m: against
    the latest setpoint and, when the CSV has it, stamp-paired."""
    a = np.genfromtxt(csv, delimiter=",", names=True)
    if a.size < 2:
        return {}
    last = a[a["cycle"] == a["cycle"].max()]
    out = {"last_cycle_rms_m": float(np.sqrt(np.mean(last["error_m"] ** 2)))}
    if "model_error_m" in a.dtype.names:
        m = last["model_error_m"][np.isfinite(last["model_error_m"])]
        if m.size:
            out["last_cycle_model_rms_m"] = float(np.sqrt(np.mean(m**2)))
    return out


def run(
    plants=("nominal", "mismatch"),
    paths=("circle", "tilt_circle"),
    controllers=DEFAULT_CONTROLLERS,
    out: Path = Path("out/bench_closed_loop"),
    cycles: int = 3,
    rate_hz: float = 50.0,
    model_path: str = "",
    progress=None,
) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    probe = Probe(random_domain_id(), "pcr_bench_cl")
    rows = []
    load_before = os.getloadavg()
    try:
        for plant in plants:
            for path in paths:
                for ctl in controllers:
                    row = run_one(probe, plant, path, ctl, out, cycles, rate_hz, model_path)
                    rows.append(row)
                    if progress:
                        progress(row)
    finally:
        probe.close()
    res = dict(
        rows=rows,
        plots=write_plots(rows, out),
        goal_rms_m=GOAL_RMS_M,
        environment=dict(
            machine_info(),
            load_average_before=list(load_before),
            load_average_after=list(os.getloadavg()),
            cpus=os.cpu_count(),
            rmw=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
        ),
        settings=dict(cycles=cycles, rate_hz=rate_hz, paths=PATHS, controllers=CONTROLLERS),
    )
    res["goal"] = goal_verdict(rows)
    (out / "closed_loop.json").write_text(json.dumps(res, indent=2, sort_keys=True, default=str))
    return res


def goal_verdict(rows) -> dict:
    """Mismatched plant, circle: best integral controller's paired (else latest) position RMS vs the goal."""
    cand = [
        r
        for r in rows
        if r.get("ok")
        and r["plant"] == "mismatch"
        and r["path"] == "circle"
        and "integral" in r["controller"]
    ]
    out = {}
    for r in cand:
        paired = r.get("model_rms_m") is not None
        rms = r["model_rms_m"] if paired else r.get("rms_m")
        out[r["controller"]] = dict(
            rms_m=rms,
            paired=paired,
            met=bool(rms is not None and rms <= GOAL_RMS_M),
            latest_rms_m=r.get("rms_m"),
            last_cycle_rms_m=r.get("last_cycle_rms_m"),
        )
    return out


def _mm(v):
    return "-" if v is None else f"{v * 1e3:.3f}"


def _deg(v):
    return "-" if v is None else f"{v:.3f}"


def format_table(res: dict) -> str:
    head = (
        "plant",
        "path",
        "controller",
        "pos RMS",
        "pos max",
        "last-cycle RMS",
        "paired RMS",
        "paired max",
        "paired last-cycle",
        "ori RMS",
        "ori max",
        "ori paired RMS",
        "load",
    )
    rows = []
    for r in res["rows"]:
        if not r.get("ok"):
            rows.append(
                (
                    r["plant"],
                    r["path"],
                    r["controller"],
                    "failed",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    f"{r['load_average_1min']:.2f}",
                )
            )
            continue
        rows.append(
            (
                r["plant"],
                r["path"],
                r["controller"],
                _mm(r.get("rms_m")),
                _mm(r.get("max_m")),
                _mm(r.get("last_cycle_rms_m")),
                _mm(r.get("model_rms_m")),
                _mm(r.get("model_max_m")),
                _mm(r.get("last_cycle_model_rms_m")),
                _deg(r.get("orientation_rms_deg")),
                _deg(r.get("orientation_max_deg")),
                _deg(r.get("orientation_model_rms_deg")),
                f"{r['load_average_1min']:.2f}",
            )
        )
    w = [max(len(str(x[i])) for x in rows + [head]) for i in range(len(head))]
    lines = [
        "closed loop over DDS (trajectory -> inverse -> simulator, 3 processes); position in mm "
        "(latest setpoint / stamp-paired), orientation in deg",
        "  ".join(h.ljust(w[i]) for i, h in enumerate(head)),
    ]
    lines += ["  ".join(str(c).ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    env = res["environment"]
    lines.append(
        f"load average (1 min) before / after: {env['load_average_before'][0]:.2f} / "
        f"{env['load_average_after'][0]:.2f} on {env['cpus']} CPUs (per run: last column)"
    )
    for ctl, g in res.get("goal", {}).items():
        lines.append(
            f"goal (mismatch, circle, {ctl}): {'paired' if g['paired'] else 'latest-setpoint'} "
            f"position RMS {_mm(g['rms_m'])} mm "
            f"{'<=' if g['met'] else '>'} {GOAL_RMS_M * 1e3:g} mm ({'met' if g['met'] else 'NOT met'})"
        )
    if res.get("plots"):
        lines.append("plots: " + ", ".join(res["plots"]))
    return "\n".join(lines)


def write_plots(rows, out: Path) -> list[str]:
    """One PNG per (plant, path): paired (else latest) position error over time for every controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    groups = {}
    for r in rows:
        if r.get("ok") and r.get("csv"):
            groups.setdefault((r["plant"], r["path"]), []).append(r)
    for (plant, path), rs in groups.items():
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for r in rs:
            a = np.genfromtxt(r["csv"], delimiter=",", names=True)
            if not a.size:
                continue
            err = a["model_error_m"] if "model_error_m" in a.dtype.names else a["error_m"]
            ax.plot(a["time_s"], err * 1e3, lw=1, label=r["controller"])
        ax.set(
            xlabel="time [s]",
            ylabel="position error, stamp-paired [mm]",
            title=f"closed loop, {path}, {plant} plant",
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        f = out / f"{plant}_{path}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(str(f))
    return files


# -------------------------------------------------------------------------------------------- CLI
def cmd_bench_closed_loop(args) -> int:
    import sys

    from pcr_core.errors import PCRInputError

    def split(text, known, what):
        items = [x.strip() for x in str(text).split(",") if x.strip()]
        bad = [x for x in items if x not in known]
        if not items or bad:
            raise PCRInputError(f"--{what}: unknown {bad or text!r}; choose from {', '.join(known)}")
        return items

    controllers = split(args.controllers, tuple(CONTROLLERS), "controllers")
    paths = split(args.paths, tuple(PATHS), "paths")
    plants = [x.strip() for x in str(args.plants).split(",") if x.strip()]
    try:
        for p in plants:
            plant_file(p)
    except (ValueError, FileNotFoundError) as exc:
        raise PCRInputError(str(exc)) from None
    if not 1 <= args.cycles <= 100:
        raise PCRInputError(f"--cycles must be in [1, 100], got {args.cycles}")

    def progress(r):
        if not args.json:
            what = (
                f"paired RMS {_mm(r.get('model_rms_m'))} mm, latest {_mm(r.get('rms_m'))} mm"
                if r.get("ok")
                else "FAILED"
            )
            print(
                f"  {r['plant']:>8} {r['path']:>11} {r['controller']:<20} {what} (load "
                f"{r['load_average_1min']:.2f})",
                file=sys.stderr,
                flush=True,
            )

    res = run(plants, paths, controllers, Path(args.out), args.cycles, args.rate, args.model or "", progress)
    if args.json:
        print(json.dumps(res, indent=2, sort_keys=True, default=str))
    else:
        print(format_table(res))
    return 0 if all(r.get("ok") for r in res["rows"]) else 1


def add_arguments(b) -> None:
    b.add_argument(
        "--plants",
        default="nominal,mismatch",
        help="comma-separated: nominal, mismatch (config/plant_mismatch.yaml) or plant files",
    )
    b.add_argument("--paths", default="circle,tilt_circle", help=f"comma-separated of {', '.join(PATHS)}")
    b.add_argument(
        "--controllers",
        default=",".join(DEFAULT_CONTROLLERS),
        help=f"comma-separated of {', '.join(CONTROLLERS)}",
    )
    b.add_argument("--cycles", type=int, default=3, help="cycles per run (default 3)")
    b.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz (default 50)")
    b.add_argument("--model", default=None, help="model file/directory (default: the shipped model)")
    b.add_argument("--out", default="out/bench_closed_loop", help="CSV, plots and JSON directory")
    b.add_argument("--json", action="store_true", help="JSON instead of the table")
    b.set_defaults(func=cmd_bench_closed_loop)


def register(subparsers) -> None:
    """Entry point (group ``pcr.commands``): ``pcr bench closed-loop``."""
    from pcr_core.cli.common import bench_subparsers

    b = bench_subparsers(subparsers).add_parser(
        "closed-loop", help="closed-loop tracking vs nominal and mismatched plant (3 node processes per run)"
    )
    add_arguments(b)
