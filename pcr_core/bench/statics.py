"""Benchmarks of the closed-chain statics: ``pcr bench statics`` and ``pcr bench convergence``.

Statics: on seeded random tension vectors (uniform in the bounds) time cold solves (from the
straight rest state), warm solves (a path of small tension steps, each warm-started from the
previous equilibrium, i.e. from its first-order predictor), a SoRoSim-style baseline in the same
process (the same scaled residual solved by ``scipy.optimize.fsolve`` with a finite-difference
Jacobian from the rest state) and the ``solve_batch`` throughput on 1 and on all threads. Times are
wall-clock seconds per solve (``time.perf_counter`` around the public call, input checks included);
warm solves also in thread CPU time (``time.thread_time``, what the peer's ``std::clock`` measures),
and per Newton iteration (solve time / iterations). The peer (John Till's ContinuumRobotExamples,
CSG IK speed-up Cpp_5) is shown with its published rate and, with ``peer_cmd``, timed in the same
run: the command (its "Solution rate: <Hz>" line parsed) runs side by side with our warm solves, each
on its own core, and the ratio is the median over three such pairs (:func:`peer_pairs`). The batch scaling
is compared with a
pure-compute loop's on the same threads, timed back to back (:func:`parallel_compute_probe`). Convergence:
platform
position against strain orders and Gauss points versus a high-order reference, and the
Bisshopp-Drucker cantilever error versus order.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import time

import numba
import numpy as np

from pcr_core.bench.common import PEERS, timing_stats
from pcr_core.config import RobotConfig
from pcr_core.machine import load_line, machine_info
from pcr_core.paper import PAPER_SOLVE_S
from pcr_core.strain_basis import STRAIN_MODES
from pcr_core.tension_vector import random_tensions

TARGETS = (  # (key, description, limit, kind)
    ("accurate_cold_median_ms", "accurate cold median <= 5 ms", 5.0, "max"),
    ("accurate_warm_median_ms", "accurate warm median <= 1 ms", 1.0, "max"),
    ("paper_cold_median_ms", "paper cold median <= 1 ms", 1.0, "max"),
    ("accurate_speedup_vs_fsolve", ">= 20x faster than fsolve (accurate, cold medians)", 20.0, "min"),
    ("accurate_batch_solves_per_s", "solve_batch >= 2000 solves/s (accurate)", 2000.0, "min"),
    (
        "accurate_batch_scaling_share",
        "solve_batch thread scaling >= 0.85 x a pure-compute loop's",
        0.85,
        "min",
    ),
)

#: with a peer command: our warm solve against the peer's, alternated in the same run
PEER_TARGET = (
    "peer_ratio_warm_wall",
    "accurate warm / Till Cpp_5 warm (side by side, median of 3) <= 0.5x",
    0.5,
    "max",
)
#: with a peer command and a peer robot: our cold solve of that robot against the peer's
PEER_COLD_TARGET = (
    "peer_ratio_cold_wall",
    "peer robot cold / peer cold (side by side, median of 3) <= 0.5x",
    0.5,
    "max",
)


def _stats(times_s) -> dict:
    """Per-solve statistics in ms (n, mean, std (ddof 1), median, p95, max)."""
    return timing_stats(times_s, 1e3, "ms", ("n", "mean", "std", "median", "p95", "max"), ddof=1)


def tension_path(robot, n: int, seed: int, step: float = 0.2) -> np.ndarray:
    """A random walk of ``n`` tension vectors (n, M) with steps uniform in [-step, step] N, in the
    bounds (M = robot.n_tensions; the same walk for the same M and seed)."""
    lo, hi = robot.tension_bounds
    m = robot.n_tensions
    rng = np.random.default_rng(seed + 1)
    path = np.empty((int(n), m))
    path[0] = rng.uniform(lo, hi)
    for i in range(1, int(n)):
        path[i] = np.clip(path[i - 1] + rng.uniform(-step, step, m), lo, hi)
    return path


def _warm_up(robot) -> None:
    """Compile (or load from the cache) every kernel the timings use."""
    T = random_tensions(robot, 20, 12345)
    eq = robot.solve(T[0])
    robot.solve(T[1], guess=eq)
    robot.solve_batch(T[:3])
    robot.solve_batch(T)
    robot.residual(eq.state[None], T[:1], jacobian=False)


def rest_state(robot) -> np.ndarray:
    """The solver state of the straight rest pose (q = 0, platform at rest, no tip forces)."""
    return robot.solve(robot.tension_bounds[0].copy()).state.copy()


def fsolve_baseline(robot, T: np.ndarray, x0: np.ndarray):
    """SoRoSim-style solve: scipy fsolve (MINPACK hybrd, finite-difference Jacobian) on the scaled
    residual ``robot.residual(x, T)[0] * robot.row_scale`` from the rest state ``x0``, the state
    (rotation vector included) treated as a plain vector. Returns (position, ok, n evaluations)."""
    from scipy.optimize import fsolve

    scale = robot.row_scale
    T1 = T[None]

    def fun(x):
        return robot.residual(x[None], T1, jacobian=False)[0][0] * scale

    x, info, ier, _ = fsolve(fun, x0, full_output=True, xtol=1e-12)
    return robot.unpack(x[None])[1][0].copy(), bool(ier == 1), int(info["nfev"])


def warm_times(robot, path, progress=None, desc: str = "warm"):
    """Warm solves along a tension path (N, 9), each from the previous equilibrium: per step wall
    and thread-CPU seconds, iterations and convergence (lists)."""
    prev = robot.solve(path[0])
    wall, cpu, iters, ok = [], [], [], []
    for T in progress(path[1:], desc=desc) if progress else path[1:]:
        c0, t0 = time.thread_time(), time.perf_counter()
        prev = robot.solve(T, guess=prev)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        iters.append(prev.iterations)
        ok.append(prev.converged)
    return wall, cpu, iters, ok


def cold_times(robot, tensions, n: int):
    """``n`` cold solves (from the straight rest state) of one tension vector: per solve wall and
    thread-CPU seconds and convergence (lists)."""
    wall, cpu, ok = [], [], []
    for _ in range(int(n)):
        c0, t0 = time.thread_time(), time.perf_counter()
        eq = robot.solve(tensions)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        ok.append(eq.converged)
    return wall, cpu, ok


def _time_preset(name: str, n: int, seed: int, progress, robot=None) -> dict:
    """Cold, warm and fsolve timings of the preset ``name``, or of ``robot`` (a ParallelRobot, e.g.
    from a robot file) labelled ``name``."""
    from pcr_core.closed_chain import ParallelRobot

    robot = ParallelRobot.from_preset(name) if robot is None else robot
    _warm_up(robot)
    Ts = random_tensions(robot, n, seed)
    cold_t, cold = [], []
    for T in progress(Ts, desc=f"{name}: cold"):
        t0 = time.perf_counter()
        eq = robot.solve(T)
        cold_t.append(time.perf_counter() - t0)
        cold.append(eq)
    path = tension_path(robot, n + 1, seed)
    warm_t, warm_cpu, warm_iters, warm_ok = warm_times(robot, path, progress, f"{name}: warm")
    cold_iters = np.array([max(e.iterations, 1) for e in cold])
    warm_per_it = np.asarray(warm_t) / np.maximum(np.asarray(warm_iters), 1)
    x0 = rest_state(robot)
    fs_t, fs_ok, fs_err, fs_nfev = [], [], [], []
    for T, eq in progress(list(zip(Ts, cold)), desc=f"{name}: fsolve"):
        t0 = time.perf_counter()
        p, ok, nfev = fsolve_baseline(robot, T, x0)
        fs_t.append(time.perf_counter() - t0)
        fs_ok.append(ok)
        fs_nfev.append(nfev)
        fs_err.append(float(np.linalg.norm(p - eq.position)))
    fs_err = np.asarray(fs_err)
    fs_ok = np.asarray(fs_ok)
    cold_stats, warm_stats, fs_stats = _stats(cold_t), _stats(warm_t), _stats(fs_t)
    return {
        "preset": name,
        "unknowns": robot.nx,
        "dof": robot.n_legs * robot.n_dof + 6,
        "legs": robot.n_legs,
        "tensions": robot.n_tensions,
        "cold": {
            **cold_stats,
            "converged": int(sum(e.converged for e in cold)),
            "mean_iterations": float(np.mean([e.iterations for e in cold])),
        },
        "warm": {
            **warm_stats,
            "converged": int(sum(warm_ok)),
            "mean_iterations": float(np.mean(warm_iters)),
            "step_n": 0.2,
            "cpu_median_ms": float(np.median(warm_cpu)) * 1e3,
            "per_iteration_median_ms": float(np.median(warm_per_it)) * 1e3,
        },
        "cold_per_iteration_median_ms": float(np.median(np.asarray(cold_t) / cold_iters)) * 1e3,
        "fsolve": {
            **fs_stats,
            "converged": int(fs_ok.sum()),
            "mean_nfev": float(np.mean(fs_nfev)),
            "max_position_diff_m": float(fs_err[fs_ok].max()) if fs_ok.any() else None,
            "agree_1um": int(np.sum(fs_ok & (fs_err < 1e-6))),
        },
        "speedup_vs_fsolve": {
            "median": fs_stats["median_ms"] / cold_stats["median_ms"],
            "mean": fs_stats["mean_ms"] / cold_stats["mean_ms"],
        },
        "speedup_vs_paper": {"mean": PAPER_SOLVE_S["mean"] * 1e3 / cold_stats["mean_ms"]},
    }


def _batch_throughput(name: str, n: int, seed: int, repeats: int = 5, robot=None) -> dict:
    """``solve_batch`` on ``n`` random configurations on all threads and on one, and a pure-compute
    loop the same way (this machine's ceiling for that thread count: :func:`parallel_compute_probe`),
    the four runs back to back ``repeats`` times (the machine's speed drifts): solves/s of the median
    run, the scalings as medians of the per-repeat ratios, and their share (ours / the loop's) as the
    median of the per-repeat shares. ``robot``: a ParallelRobot labelled ``name`` instead of the preset."""
    from pcr_core.closed_chain import ParallelRobot

    robot = ParallelRobot.from_preset(name) if robot is None else robot
    _warm_up(robot)
    parallel_compute_probe(4, 10)
    Ts = random_tensions(robot, n, seed + 2)
    threads = int(numba.get_num_threads())
    walls, walls1, scaling, machine, converged = [], [], [], [], 0
    try:
        for _ in range(int(repeats)):
            t = {}
            for n_threads in (threads, 1):
                numba.set_num_threads(n_threads)
                t0 = time.perf_counter()
                batch = robot.solve_batch(Ts)
                t[("batch", n_threads)] = time.perf_counter() - t0
                t0 = time.perf_counter()
                parallel_compute_probe(64, 400_000)
                t[("probe", n_threads)] = time.perf_counter() - t0
            converged = int(batch.converged.sum())
            walls.append(t[("batch", threads)])
            walls1.append(t[("batch", 1)])
            scaling.append(t[("batch", 1)] / t[("batch", threads)])
            machine.append(t[("probe", 1)] / t[("probe", threads)])
    finally:
        numba.set_num_threads(threads)
    dt, dt1 = float(np.median(walls)), float(np.median(walls1))
    return {
        "preset": name,
        "n": int(n),
        "repeats": int(repeats),
        "wall_s": dt,
        "wall_s_runs": walls,
        "solves_per_s": n / dt,
        "best_solves_per_s": n / min(walls),
        "converged": converged,
        "threads": threads,
        "one_thread_solves_per_s": n / dt1,
        "scaling_vs_one_thread": float(np.median(scaling)),
        "machine_scaling": float(np.median(machine)),
        "scaling_share": float(np.median(np.asarray(scaling) / np.asarray(machine))),
    }


@numba.njit(cache=True, parallel=True)
def parallel_compute_probe(n, m):
    """n independent floating-point recurrences of m steps (no memory traffic): the reference a
    parallel benchmark's scaling is compared with (:func:`_batch_throughput`)."""
    out = np.zeros(n)
    for i in numba.prange(n):
        a, acc = 1.0 + i * 1e-9, 0.0
        for _ in range(m):
            a = a * 0.999999 + 1e-7
            acc += a * a
        out[i] = acc
    return out


def _progress(enabled: bool):
    if not enabled:
        return lambda it, desc=None: it
    from tqdm import tqdm

    return lambda it, desc=None: tqdm(it, desc=desc, leave=False)


def run_peer(cmd: str, timeout_s: float = 600.0) -> dict:
    """Run an external benchmark executable once (e.g. the peer's Cpp_5 build) and parse its
    "Solution rate: <Hz>" line; its wall time is recorded too."""
    t0 = time.perf_counter()
    proc = subprocess.run(shlex.split(cmd), capture_output=True, text=True, timeout=timeout_s)
    return {**_peer_rate(cmd, proc.returncode, proc.stdout), "wall_s": time.perf_counter() - t0}


def _peer_rate(cmd: str, returncode: int, stdout: str) -> dict:
    m = re.search(r"Solution rate:\s*([0-9.eE+-]+)\s*Hz", stdout)
    rate = float(m.group(1)) if m else None
    return {
        "cmd": cmd,
        "returncode": returncode,
        "rate_hz": rate,
        "per_solve_us": 1e6 / rate if rate else None,
        "stdout": stdout[-500:],
    }


def peer_pairs(cmd: str, seed: int, pairs: int = 3, steps: int = 5000, robot=None, tensions=None) -> dict:
    """The peer against our warm solve, ``pairs`` times. With two or more CPUs the two run **at the
    same time, each pinned to its own core** (this machine's speed drifts by tens of percent over
    seconds; run side by side, both see the same drift): the peer on the second core, our warm solves
    of the accurate preset (a tension random walk, 0.2 N steps, ``steps`` per lap) on the first, lap
    after lap until the peer exits. On one CPU they alternate. The ratio is ours / peer per solve,
    wall and thread CPU against the peer's std::clock rate; the median over pairs is the figure.
    With ``robot`` (a solver of a robot file, :func:`peer_solver`) and its ``tensions`` (N), our side
    is instead the cold solve of that robot at those tensions (from rest, as a peer solving from its
    zero guess), laps of 20 solves; the peer then times its cold solve of the same robot (the
    result records our solve's Newton ``iterations``)."""
    import os

    from pcr_core.closed_chain import ParallelRobot

    ours_info = {}
    if robot is None:
        ours = "accurate warm"
        robot = ParallelRobot.from_preset("accurate")
        _warm_up(robot)
        path = tension_path(robot, steps + 1, seed + 7)

        def lap():
            w, c, _, k = warm_times(robot, path)
            return w, c, k
    else:
        ours = f"{robot.config.name} cold"
        T = np.asarray(tensions, dtype=float)
        first = robot.solve(T)  # compiled (or loaded from the cache) before any timing
        ours_info = {"iterations": int(first.iterations), "converged": bool(first.converged)}

        def lap():
            return cold_times(robot, T, 20)

    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    side_by_side = len(cpus) >= 2
    mine = set(cpus)
    runs = []
    try:
        for _ in range(int(pairs)):
            if side_by_side:
                os.sched_setaffinity(0, {cpus[0]})
                proc = subprocess.Popen(
                    shlex.split(cmd),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                    text=True,
                    preexec_fn=lambda: os.sched_setaffinity(0, {cpus[1]}),
                )
                wall, cpu, ok = [], [], []
                while True:  # at least one lap, then until the peer is done
                    w, c, k = lap()
                    wall += w
                    cpu += c
                    ok += k
                    if proc.poll() is not None:
                        break
                peer = _peer_rate(cmd, proc.returncode, proc.stdout.read())
            else:
                peer = run_peer(cmd)
                wall, cpu, ok = lap()
            if not peer["per_solve_us"]:
                return {"runs": runs, "failed": peer}
            runs.append(
                {
                    "peer_us": peer["per_solve_us"],
                    "ours_wall_us": float(np.median(wall)) * 1e6,
                    "ours_cpu_us": float(np.median(cpu)) * 1e6,
                    "solves": len(wall),
                    "converged": int(sum(ok)),
                    "ratio_wall": float(np.median(wall)) * 1e6 / peer["per_solve_us"],
                    "ratio_cpu": float(np.median(cpu)) * 1e6 / peer["per_solve_us"],
                }
            )
    finally:
        if side_by_side:
            os.sched_setaffinity(0, mine)
    return {
        "ours": ours,
        **ours_info,
        "runs": runs,
        "steps": int(steps),
        "side_by_side": side_by_side,
        "ratio_wall": float(np.median([r["ratio_wall"] for r in runs])),
        "ratio_cpu": float(np.median([r["ratio_cpu"] for r in runs])),
        "peer_us": float(np.median([r["peer_us"] for r in runs])),
    }


def peer_solver(config):
    """Our solver of a robot file for the peer's cold solve: a single robot (``platform: false``)
    is one clamped rod, :meth:`pcr_core.rod.Rod.from_config` (its orders and n_gauss); a parallel
    robot its :class:`~pcr_core.closed_chain.ParallelRobot`."""
    if not config.platform:
        from pcr_core.rod import Rod

        return Rod.from_config(config)
    from pcr_core.closed_chain import ParallelRobot

    return ParallelRobot(config)


def run_statics(
    n: int = 100,
    seed: int = 0,
    batch_n: int = 2000,
    progress: bool = False,
    peer_cmd: str | None = None,
    peer_robot=None,
    peer_tensions=None,
    robots=None,
) -> dict:
    """The statics benchmark (see the module docstring); returns a JSON-able dict. With
    ``peer_cmd`` the peer's executable is timed in the same run, between the two presets; with
    ``peer_robot`` (a solver of a robot file, :func:`peer_solver`) and ``peer_tensions`` too, against
    our cold solve of that robot (:func:`peer_pairs`), e.g. Till's helical Cpp_2 against
    config/robots/till_helical.yaml.

    ``robots``: a list of (label, ParallelRobot) timed in turn instead of the two presets (e.g. a
    robot file, or robots of three and six legs for the scaling with legs), the batch throughput
    that of the first; the speed targets, set for the paper's robot, are then not checked (none)."""
    prog = _progress(progress)
    if robots:
        return _run_robots(robots, n, seed, batch_n, prog)
    presets = {"accurate": _time_preset("accurate", n, seed, prog)}
    peer = {"published": PEERS["till_cpp5"]}
    presets["paper"] = _time_preset("paper", n, seed, prog)
    if peer_cmd:
        peer["measured"] = peer_pairs(peer_cmd, seed, robot=peer_robot, tensions=peer_tensions)
    pub = PEERS["till_cpp5"]["rate_hz"]
    peer["ratio_warm_vs_published"] = [presets["accurate"]["warm"]["median_ms"] * 1e-3 * r for r in pub]
    batch = _batch_throughput("accurate", batch_n, seed)
    acc, pap = presets["accurate"], presets["paper"]
    values = {
        "accurate_cold_median_ms": acc["cold"]["median_ms"],
        "accurate_warm_median_ms": acc["warm"]["median_ms"],
        "paper_cold_median_ms": pap["cold"]["median_ms"],
        "accurate_speedup_vs_fsolve": acc["speedup_vs_fsolve"]["median"],
        "accurate_batch_solves_per_s": batch["solves_per_s"],
        "accurate_batch_scaling_share": batch["scaling_share"],
    }
    goals = list(TARGETS)
    if peer.get("measured", {}).get("runs") and "failed" not in peer["measured"]:
        cold = peer_robot is not None
        values[(PEER_COLD_TARGET if cold else PEER_TARGET)[0]] = peer["measured"]["ratio_wall"]
        goals.append(PEER_COLD_TARGET if cold else PEER_TARGET)
    targets = []
    for key, desc, limit, kind in goals:
        v = values[key]
        targets.append(
            {
                "key": key,
                "target": desc,
                "value": v,
                "limit": limit,
                "pass": bool(v <= limit if kind == "max" else v >= limit),
            }
        )
    return {
        "benchmark": "statics",
        "n": int(n),
        "seed": int(seed),
        "presets": presets,
        "batch": batch,
        "paper_reference_s": PAPER_SOLVE_S,
        "peer": peer,
        "targets": targets,
        "all_pass": all(t["pass"] for t in targets),
        "machine": machine_info(),
    }


def _run_robots(robots, n: int, seed: int, batch_n: int, prog) -> dict:
    """run_statics for the given (label, ParallelRobot) list: their timings, the first one's batch
    throughput, no targets; each robot's warm median relative to the first's (``warm_vs_first``)."""
    presets = {}
    for label, robot in robots:
        if label in presets:
            label = f"{label} ({len(presets)})"
        presets[label] = _time_preset(label, n, seed, prog, robot=robot)
    first = next(iter(presets.values()))
    for p in presets.values():
        p["warm_vs_first"] = {
            "median": p["warm"]["median_ms"] / first["warm"]["median_ms"],
            "cpu_median": p["warm"]["cpu_median_ms"] / first["warm"]["cpu_median_ms"],
        }
    label, robot = next(iter(presets)), robots[0][1]
    return {
        "benchmark": "statics",
        "n": int(n),
        "seed": int(seed),
        "presets": presets,
        "batch": _batch_throughput(label, batch_n, seed, robot=robot),
        "paper_reference_s": PAPER_SOLVE_S,
        "peer": None,
        "targets": [],
        "all_pass": None,
        "machine": machine_info(),
    }


def format_statics(res: dict) -> str:
    """A readable table of :func:`run_statics` results."""
    lines = [
        f"statics benchmark: n = {res['n']} random tension vectors (seed {res['seed']}), "
        "times per solve in ms",
        "",
        f"{'preset':<9} {'solver':<22} {'mean':>9} {'std':>9} {'median':>9} {'p95':>9} "
        f"{'conv':>8} {'iters':>6}",
    ]
    for name, p in res["presets"].items():
        for key, label in (
            ("cold", "Newton cold (rest)"),
            ("warm", "Newton warm (path)"),
            ("fsolve", "fsolve FD (SoRoSim-like)"),
        ):
            s = p[key]
            it = s.get("mean_iterations", s.get("mean_nfev"))
            lines.append(
                f"{name:<9} {label:<22} {s['mean_ms']:9.3f} {s['std_ms']:9.3f} "
                f"{s['median_ms']:9.3f} {s['p95_ms']:9.3f} {s['converged']:>4}/{s['n']:<3} "
                f"{it:6.1f}"
            )
        lines.append(
            f"{'':<9} per Newton iteration (median): cold {p['cold_per_iteration_median_ms']:.3f} ms, "
            f"warm {p['warm']['per_iteration_median_ms']:.3f} ms; warm thread CPU median "
            f"{p['warm']['cpu_median_ms']:.3f} ms"
        )
        if "warm_vs_first" in p:
            rel = p["warm_vs_first"]
            lines.append(
                f"{'':<9} {p['legs']} legs, {p['tensions']} tensions, {p['unknowns']} unknowns; warm / the "
                f"first robot's: {rel['median']:.2f}x (wall median), {rel['cpu_median']:.2f}x (thread CPU)"
            )
        fs = p["fsolve"]
        lines.append(
            f"{'':<9} speed-up vs fsolve: {p['speedup_vs_fsolve']['median']:.1f}x (median), "
            f"{p['speedup_vs_fsolve']['mean']:.1f}x (mean); vs paper 256 ms mean: "
            f"{p['speedup_vs_paper']['mean']:.0f}x; fsolve = Newton within 1 um: "
            f"{fs['agree_1um']}/{fs['n']}"
        )
    lines.append(
        f"{'paper':<9} {'SoRoSim (reported)':<22} {PAPER_SOLVE_S['mean'] * 1e3:9.3f} "
        f"{PAPER_SOLVE_S['std'] * 1e3:9.3f}"
    )
    peer = res["peer"] or {"published": PEERS["till_cpp5"], "ratio_warm_vs_published": None}
    pub = peer["published"]
    lo_hz, hi_hz = pub["rate_hz"]
    lines.append(
        f"{'peer':<9} {'Till CSG IK Cpp_5':<22} {'':>9} {'':>9} {1e3 / hi_hz:9.3f}-{1e3 / lo_hz:.3f} "
        f"(published {lo_hz:.0f}-{hi_hz:.0f} Hz, {pub['unknowns']} unknowns, warm)"
    )
    ratio = peer["ratio_warm_vs_published"]
    if ratio:
        lines.append(f"{'':<9} ours accurate warm / peer published: {min(ratio):.2f}-{max(ratio):.2f}x")
    if "measured" in peer:
        m = peer["measured"]
        if "failed" in m:
            lines.append(f"{'':<9} peer command gave no 'Solution rate' (exit {m['failed']['returncode']})")
        else:
            pairs = ", ".join(f"{r['peer_us']:.0f}/{r['ours_wall_us']:.0f}" for r in m["runs"])
            how = "side by side, one core each" if m.get("side_by_side") else "alternated with laps of ours"
            lines.append(
                f"{'':<9} peer timed in this run against {m.get('ours', 'accurate warm')}, {how} "
                f"({len(m['runs'])} pairs, peer/ours us: {pairs}): ours / peer {m['ratio_wall']:.2f}x "
                f"(wall), {m['ratio_cpu']:.2f}x (thread CPU; the peer's std::clock)"
            )
    b = res["batch"]
    lines += [
        "",
        f"solve_batch ({b['preset']}): {b['n']} configurations in {b['wall_s']:.3f} s "
        f"(median of {b['repeats']} runs) = {b['solves_per_s']:.0f} solves/s on {b['threads']} "
        f"threads (best run {b['best_solves_per_s']:.0f}/s; {b['converged']} converged); 1 thread "
        f"{b['one_thread_solves_per_s']:.0f}/s, scaling {b['scaling_vs_one_thread']:.2f}x (a pure-compute "
        f"loop: {b['machine_scaling']:.2f}x)",
        "",
        "targets:" if res["targets"] else "targets: none (they are the paper robot's; run without --robot)",
    ]
    for t in res["targets"]:
        lines.append(f"  [{'PASS' if t['pass'] else 'FAIL'}] {t['target']:<55} {t['value']:.4g}")
    lines.append(load_line(res["machine"]))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- convergence
def convergence_tensions(robot, n_random: int = 48, seed: int = 0) -> np.ndarray:
    """Random tension vectors plus extremes: zero, all max, each tendon alone at max, each leg's
    three at max, one tendon per leg at max (each pattern)."""
    lo, hi = robot.tension_bounds
    ext = [lo.copy(), hi.copy()]
    for j in range(9):
        t = lo.copy()
        t[j] = hi[j]
        ext.append(t)
    for leg in range(3):
        t = lo.copy()
        t[3 * leg : 3 * leg + 3] = hi[3 * leg : 3 * leg + 3]
        ext.append(t)
    for k in range(3):
        t = lo.copy()
        t[k::3] = hi[k::3]
        ext.append(t)
    return np.vstack([random_tensions(robot, n_random, seed), np.array(ext)])


def _orders_all(order: int) -> dict:
    return {m: int(order) for m in STRAIN_MODES}


def convergence_cases() -> list:
    """(label, config) of the discretisations compared against the reference."""
    cases = [("paper (bx,by,el order 0; 5 Gauss)", RobotConfig.from_preset("paper"))]
    for o in range(5):
        cases.append(
            (f"all modes order {o}; 5 Gauss", RobotConfig(name=f"all{o}", orders=_orders_all(o), n_gauss=5))
        )
    acc = RobotConfig.from_preset("accurate")
    for ng in (3, 5, 8):
        label = f"accurate preset; {ng} Gauss"
        cases.append((label, RobotConfig(name="accurate", orders=dict(acc.orders), n_gauss=ng)))
    cases.append(("all modes order 2; 8 Gauss", RobotConfig(name="all2", orders=_orders_all(2), n_gauss=8)))
    return cases


#: the reference discretisation of the convergence study
REFERENCE = {"orders": _orders_all(6), "n_gauss": 10}

BISSHOPP_DRUCKER = {
    1: (0.30172, 0.05643),
    2: (0.49346, 0.16064),
    5: (0.71379, 0.38763),
    10: (0.81061, 0.55500),
}


def bisshopp_drucker_errors(orders=range(7), stiffen: float = 1e6) -> list:
    """Relative error of tip deflection and axial shortening vs Bisshopp & Drucker, all modes at
    each order, G A and E A multiplied by ``stiffen`` (inextensible limit)."""
    from pcr_core.rod import Rod

    rows = []
    for o in orders:
        rod = Rod(orders=_orders_all(o))
        m = rod.model
        m.scale_section(shear=stiffen, axial=stiffen)
        EI, L = m.sigma[0, 0], m.length
        row = {"order": int(o), "n_gauss": int(m.n_gauss)}
        for alpha, (ref_d, ref_s) in BISSHOPP_DRUCKER.items():
            sol = rod.solve(tip_force=(alpha * EI / L**2, 0.0, 0.0))
            d, s = sol.tip_position[0] / L, (L - sol.tip_position[2]) / L
            row[f"alpha{alpha}"] = {
                "deflection": d,
                "shortening": s,
                "converged": sol.converged,
                "err_deflection": d / ref_d - 1.0,
                "err_shortening": s / ref_s - 1.0,
            }
        rows.append(row)
    return rows


def run_convergence(n_random: int = 48, seed: int = 0, progress: bool = False) -> dict:
    from pcr_core.closed_chain import ParallelRobot

    prog = _progress(progress)
    ref_robot = ParallelRobot(RobotConfig(name="reference", **REFERENCE))
    Ts = convergence_tensions(ref_robot, n_random, seed)
    ref = ref_robot.solve_batch(Ts)
    ok = ref.converged.copy()
    rows = []
    for label, cfg in prog(convergence_cases(), desc="discretisations"):
        robot = ParallelRobot(cfg)
        b = robot.solve_batch(Ts)
        good = ok & b.converged
        d = np.linalg.norm(b.positions - ref.positions, axis=1)[good] * 1e3
        rows.append(
            {
                "case": label,
                "orders": {m: int(cfg.orders.get(m, -1)) for m in STRAIN_MODES},
                "n_gauss": int(cfg.n_gauss),
                "dof_per_leg": robot.n_dof,
                "max_mm": float(d.max()),
                "median_mm": float(np.median(d)),
                "converged": int(b.converged.sum()),
                "compared": int(good.sum()),
            }
        )
    return {
        "benchmark": "convergence",
        "n_tensions": int(len(Ts)),
        "n_random": int(n_random),
        "seed": int(seed),
        "reference": REFERENCE,
        "reference_converged": int(ok.sum()),
        "position_vs_reference": rows,
        "bisshopp_drucker": bisshopp_drucker_errors(),
    }


def format_convergence(res: dict) -> str:
    lines = [
        f"convergence: platform position vs the reference (all modes order 6, 10 Gauss points) "
        f"over {res['n_tensions']} tension vectors ({res['n_random']} random + extremes)",
        "",
        f"{'discretisation':<38} {'dof/leg':>7} {'max mm':>10} {'median mm':>10} {'conv':>7}",
    ]
    for r in res["position_vs_reference"]:
        lines.append(
            f"{r['case']:<38} {r['dof_per_leg']:>7} {r['max_mm']:10.2e} {r['median_mm']:10.2e} "
            f"{r['converged']:>3}/{res['n_tensions']}"
        )
    lines += [
        "",
        "Bisshopp-Drucker cantilever (EA, GA x 1e6): relative error of tip deflection / "
        "axial shortening, all modes at order n",
        "",
        f"{'order':>5} " + " ".join(f"{'alpha=' + str(a):>19}" for a in BISSHOPP_DRUCKER),
    ]
    for r in res["bisshopp_drucker"]:
        cells = [
            f"{r[f'alpha{a}']['err_deflection']:+9.2e}/{r[f'alpha{a}']['err_shortening']:+9.2e}"
            for a in BISSHOPP_DRUCKER
        ]
        lines.append(f"{r['order']:>5} " + " ".join(f"{c:>19}" for c in cells))
    return "\n".join(lines)
