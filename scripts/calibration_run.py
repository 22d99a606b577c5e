#!/usr/bin/env python3
"""Issue 17's workflow on the simulated mismatched plant: record calibration data, evaluate a robot.

    python scripts/calibration_run.py record --out DIR [--plan FILE | --n 150 --dwell 0.8] [--noise 5e-5]
    python scripts/calibration_run.py evaluate --out DIR NAME=ROBOT ... [--model NAME=MODEL]
        [--ann NAME=MODEL] [--runs LIST] [--rate-hz 50]
    python scripts/calibration_run.py report NAME ... --out DIR     (an evaluate folder again, no run)
    python scripts/calibration_run.py ann MODEL [--plant FILE]      (no ROS)
    python scripts/calibration_run.py timing NAME=ROBOT ... [--ann NAME=MODEL]   (no ROS)

Every run is the three installed node executables in their own processes on ROS_DOMAIN_ID (as
``ros2 run`` starts them): simulator_node with the plant file (default config/plant_mismatch.yaml),
inverse_node, trajectory_node with ``bag_path``. ``record`` plays an excitation plan (a waypoints CSV
of x,y,z rows, each point repeated for its dwell, as ``pcr calibrate plan`` writes it; without
``--plan`` random targets in the starting robot's workspace) on the uncalibrated robot in physics
mode, and writes the settled samples (pcr_core.recordings) as samples.csv next to the bag.
``evaluate`` runs, for each ROBOT (a robot file, or '' for the uncalibrated default robot), open loop
(no integral correction) on a noise-free plant: held-out points with a dwell (settled error), the
default circle with ``feedforward_time`` = the plant's lag (stamp-paired RMS), then with the integral
correction on the circle twice as fast; and writes report.json, report.md (the table) and the side-by-side
figure. The circles play at trajectory_node's ``rate_hz`` ``--rate-hz`` (default 50, its default: the
hold, the on-time test and the path's phase follow it; report.json records it and ``report`` reads it
back), the held-out plan at the default rate. Errors are taken on ``platform_pose`` (noise-free),
paired with the setpoint by stamp.

``ann`` measures an ANN's own error where the evaluation runs it, without ROS: its tensions for the
default circle's setpoints and the held-out points re-simulated with the statics of its own robot and of
the plant (no lag). ``timing`` runs the open-loop circle on a simulated clock (:func:`replay`): the same
pieces as the nodes (the inverse facade, the loop's feed-forward, the plant with its lag) with exact
timing, so that its stamp-paired error is what the loop gives without any load.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "config" / "plant_mismatch.yaml"
RATE_HZ = 50.0  # trajectory_node's default setpoint rate
SETTLE_S = 0.25
RUNS = ("heldout", "circle", "circle_fast_integral")


def log(msg: str) -> None:
    print(f"[calibration] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------- the loop
def wait_ready(node, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and node.alive:
        if "ready:" in node.log:
            return True
        time.sleep(0.2)
    return "ready:" in node.log


def _proc_cpu(pid: int) -> tuple[str, float] | None:
    """(state, user + system CPU time s) of process ``pid`` from /proc/PID/stat (Linux; an exited
    child not yet reaped still shows its totals), None where unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return fields[0], (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _wait_run(node, others: list, timeout: float) -> tuple[int, dict]:
    """Wait for trajectory_node ``node`` (a NodeProcess) to exit: (its return code, the CPU s each of
    it and ``others`` spent from its ``ready:`` line (its start-up done: the run begins) to its exit,
    read before it is reaped; None where /proc does not tell)."""
    end, first, last = time.monotonic() + timeout, None, {}
    while time.monotonic() < end:
        got = {n.name: _proc_cpu(n.proc.pid) for n in [node, *others]}
        if got[node.name] is None:
            break
        last = got
        if first is None and "ready:" in node.log:
            first = got
        if got[node.name][0] in "ZX":
            break
        time.sleep(0.1)
    rc = node.wait(max(1.0, end - time.monotonic()))
    return rc, {
        k: round(last[k][1] - first[k][1], 2) if first and first.get(k) and last.get(k) else None
        for k in [node.name, *(n.name for n in others)]
    }


def run_loop(out: Path, name: str, sim: dict, inv: dict, traj: dict, timeout: float = 1200.0) -> dict:
    """simulator_node + inverse_node, then trajectory_node until it ends; returns its summary with the
    wall times (start-up, run), ``cpu_s``: each node's user + system CPU s from trajectory_node's
    start-up done to its exit (:func:`_wait_run`), and the node logs saved in ``out``."""
    from pcr_ros.bench.harness import NodeProcess, random_domain_id

    out.mkdir(parents=True, exist_ok=True)
    domain, ns = random_domain_id(), f"/cal_{name}"
    t0 = time.monotonic()
    nodes = [
        NodeProcess("simulator_node", domain, sim, namespace=ns),
        NodeProcess("inverse_node", domain, inv, namespace=ns),
    ]
    traj_node = None
    try:
        for n in nodes:
            if not wait_ready(n, 600):
                raise RuntimeError(f"{n.name} did not start:\n{n.log[-2000:]}")
        t1 = time.monotonic()
        traj_node = NodeProcess("trajectory_node", domain, traj, namespace=ns)
        rc, cpu = _wait_run(traj_node, nodes, timeout)
        t2 = time.monotonic()
    finally:
        for n in [traj_node, *nodes]:
            if n is not None:
                n.stop()
                (out / f"{name}.{n.name}.log").write_text(n.log)
    text = traj_node.log
    if rc != 0 or "summary " not in text:
        raise RuntimeError(f"trajectory_node exited {rc}:\n{text[-2000:]}")
    summary = json.loads(text.split("summary ", 1)[1].splitlines()[0])
    summary.update(startup_s=round(t1 - t0, 1), run_s=round(t2 - t1, 1), cpu_s=cpu)
    return summary


def dwell_rows(points: np.ndarray, dwell_s: float) -> np.ndarray:
    """Each point repeated for its dwell at trajectory_node's default rate (a waypoints plan)."""
    return np.repeat(points, max(2, int(round(dwell_s * RATE_HZ))), axis=0)


def write_plan(rows: np.ndarray, path: Path) -> Path:
    np.savetxt(path, rows, delimiter=",", header="x,y,z", comments="", fmt="%.9f")
    return path


def workspace_points(robots, n: int, seed: int, margin: float = 5e-4) -> np.ndarray:
    """``n`` random targets inside every robot's reachable workspace, ``margin`` m inside the hulls."""
    from pcr_core.workspace import ReachableWorkspace

    spaces = [ReachableWorkspace.load_or_compute(r) for r in robots]
    rng = np.random.default_rng(seed)
    out = np.empty((0, 3))
    while len(out) < n:
        c = spaces[0].sample(4 * n, rng, margin=-margin)
        keep = np.ones(len(c), bool)
        for ws in spaces[1:]:
            keep &= ws.contains(c, margin=-margin)
        out = np.vstack([out, c[keep]])
    return out[:n]


def make_robot(spec: str):
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.config import RobotConfig

    if spec in ("", "accurate", "paper"):
        return ParallelRobot.from_preset(spec or "accurate")
    return ParallelRobot(RobotConfig.from_file(spec))


def plant_robot(plant_file: Path):
    from pcr_core.plant import Plant

    return Plant.from_file(plant_file).robot


# ------------------------------------------------------------------------------------ pairing
def stamped(msgs: dict, name: str):
    """(log ns, stamp ns, (n, 3) positions) of a recorded PointStamped / PoseStamped topic."""
    from pcr_ros.recording import _topic

    got = _topic(msgs, name)
    stamp = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got], dtype=np.int64)
    points = (m.point if hasattr(m, "point") else m.pose.position for _, m in got)
    pos = np.array([[p.x, p.y, p.z] for p in points])
    return np.array([t for t, _ in got], dtype=np.int64), stamp, pos.reshape(-1, 3)


def pose_errors(bag: Path):
    """Each noise-free ``platform_pose`` against the setpoint whose stamp it carries: (log ns of the
    pose, index of the setpoint, error vectors (n, 3) m) and the setpoints (log ns, positions)."""
    from pcr_ros.recording import read_bag

    msgs = read_bag(bag)
    t_log, t_stamp, targets = stamped(msgs, "target_stamped")
    p_log, p_stamp, poses = stamped(msgs, "platform_pose")
    index = {s: i for i, s in enumerate(t_stamp.tolist())}
    k = np.array([index.get(s, -1) for s in p_stamp.tolist()])
    ok = k >= 0
    return p_log[ok], k[ok], poses[ok] - targets[k[ok]], t_log, targets


def settled_errors(bag: Path, settle_s: float = SETTLE_S, points: np.ndarray | None = None) -> np.ndarray:
    """Per dwell of the setpoint: the error (3,) m of the last pose paired with it that came at least
    ``settle_s`` after the dwell began (the setpoint unchanged). With ``points`` (m), only the dwells
    on those points count, the first one on each (not a setpoint that stood still because the
    trajectory node was late, nor the return to the first point at the end)."""
    p_log, k, err, t_log, targets = pose_errors(bag)
    change = np.r_[True, np.any(np.abs(np.diff(targets, axis=0)) > 1e-12, axis=1)]
    dwell = np.cumsum(change) - 1
    start = t_log[change]
    d = dwell[k]
    ok = p_log - start[d] >= settle_s * 1e9
    last = {}
    for i in np.flatnonzero(ok):
        last[d[i]] = i
    if points is not None:
        first = {}
        for i in (last[j] for j in sorted(last)):
            on = np.flatnonzero(np.all(np.abs(points - targets[k[i]]) <= 1e-9, axis=1))
            if on.size and on[0] not in first:
                first[on[0]] = i
        return err[sorted(first.values())]
    return err[sorted(last.values())]


def stats_mm(err: np.ndarray) -> dict:
    n = np.linalg.norm(err, axis=1) * 1e3
    p50, p95 = np.percentile(n, [50, 95])
    return {
        "n": int(n.size),
        "rms_mm": float(np.sqrt(np.mean(n**2))),
        "p50_mm": float(p50),
        "p95_mm": float(p95),
        "max_mm": float(n.max()),
    }


def running_errors(bag: Path, skip_s: float) -> np.ndarray:
    """Stamp-paired pose errors of a path run after its first ``skip_s`` s of setpoints (waiting and
    settling at the first point)."""
    p_log, k, err, t_log, _ = pose_errors(bag)
    return err[p_log >= t_log[0] + skip_s * 1e9]


# ------------------------------------------------------------------------ against the path
def fit_circle(points: np.ndarray, tolerance: float = 1e-7) -> tuple[np.ndarray, float]:
    """(centre (3,) m, radius m) of the horizontal circle through ``points`` (n, 3) m (a least-squares
    fit, exact for points on one); a ValueError when they are not on one within ``tolerance`` m."""
    xy, z = points[:, :2], points[:, 2]
    a = np.column_stack([xy, np.ones(len(xy))])
    sol = np.linalg.lstsq(a, np.sum(xy**2, axis=1), rcond=None)[0]
    centre = np.array([0.5 * sol[0], 0.5 * sol[1], float(np.mean(z))])
    radius = float(np.sqrt(sol[2] + centre[0] ** 2 + centre[1] ** 2))
    off = np.abs(np.linalg.norm(xy - centre[:2], axis=1) - radius).max()
    if off > tolerance or np.ptp(z) > tolerance:
        raise ValueError(f"the setpoints are not on one horizontal circle ({1e3 * off:.3g} mm off)")
    return centre, radius


def circle_path_errors(
    t_stamp: np.ndarray,
    targets: np.ndarray,
    s_stamp: np.ndarray,
    sampled: np.ndarray,
    period: float,
    cycles: float,
    rate_hz: float = RATE_HZ,
    hold_lead: bool = True,
) -> dict:
    """trajectory_node's error against the path (``path_rms_mm``) again, from what a circle run
    recorded: each sampled point (``platform_position_sampled``: ``s_stamp`` (m,) ns, the instant it
    shows, ``sampled`` (m, 3) m) against the circle at that instant.

    The path's phase at a stamp is :func:`pcr_ros.trajectory_node.path_phase` over the running
    setpoints' timeline (``t_stamp`` (n,) ns, ``targets`` (n, 3) m from ``target_stamped``: those from
    the first that moves, the held first point before it left out), each setpoint's phase read from its
    angle on the circle (:func:`fit_circle`) less the half-period lead of ``hold_lead`` (``rate_hz``
    Hz, ``period`` s); samples before the first running setpoint or from ``cycles`` on are left out, as
    trajectory_node leaves them. Returns ``stamp_ns`` (k,), ``phase`` (k,) cycles, ``error`` (k, 3) m
    (sampled - path), ``path`` (k, 3) m and the circle's ``centre`` (3,) m and ``radius`` m."""
    from pcr_ros.trajectories import path
    from pcr_ros.trajectory_node import path_phase

    moved = np.flatnonzero(np.any(np.abs(targets - targets[0]) > 1e-12, axis=1))
    if not moved.size:
        raise ValueError("the setpoints never move: not a path run")
    stamps, running = t_stamp[moved[0] :], targets[moved[0] :]
    centre, radius = fit_circle(running)
    turn = np.unwrap(np.arctan2(running[:, 1] - centre[1], running[:, 0] - centre[0])) / (2 * np.pi)
    phase = turn - (0.5 / (rate_hz * period) if hold_lead else 0.0)
    phase -= np.round(phase[0])  # the first running setpoint is at phase 0
    timeline = list(zip(stamps.tolist(), phase.tolist()))
    at = np.array([path_phase(timeline, int(s), period, 1.0 / rate_hz) for s in s_stamp.tolist()], float)
    keep = np.isfinite(at) & (at < cycles)
    on_path = path("circle", at[keep], centre, radius).reshape(-1, 3)
    return {
        "stamp_ns": s_stamp[keep],
        "phase": at[keep],
        "error": sampled[keep] - on_path,
        "path": on_path,
        "centre": centre,
        "radius": radius,
    }


def bag_path_errors(bag: Path, period: float, cycles: float = 3.0, rate_hz: float = RATE_HZ) -> dict:
    """:func:`circle_path_errors` of a circle run's bag (``target_stamped`` and
    ``platform_position_sampled``, read with :func:`pcr_ros.recording.read_bag`) played at trajectory_node's
    ``rate_hz`` (Hz), with the run's first setpoint stamp ``t0_ns``."""
    from pcr_ros.recording import read_bag

    msgs = read_bag(bag)
    _, t_stamp, targets = stamped(msgs, "target_stamped")
    _, s_stamp, sampled = stamped(msgs, "platform_position_sampled")
    if not len(s_stamp):
        raise ValueError(f"{bag}: no platform_position_sampled recorded")
    got = circle_path_errors(t_stamp, targets, s_stamp, sampled, period, cycles, rate_hz=rate_hz)
    moved = np.flatnonzero(np.any(np.abs(targets - targets[0]) > 1e-12, axis=1))
    return {**got, "t0_ns": int(t_stamp[moved[0]])}


# ------------------------------------------------------------------------- the default circle
def default_circle(size: float = 0.01) -> tuple[np.ndarray, float]:
    """(centre (3,) m, radius m) of trajectory_node's default circle as ``evaluate`` runs it (no
    ``model_path`` / ``robot``: the shipped model places it): the model robot's rest x, y and the middle
    of the heights where the whole circle is inside the model's training domain."""
    from pcr_core.learning.model import InverseModel
    from pcr_ros.trajectories import path

    model = InverseModel.load()
    rest = np.asarray(model.make_robot().rest_position, float)
    s = np.linspace(0.0, 1.0, 200, endpoint=False)
    ok = [
        z
        for z in np.linspace(model.domain.lo[2], model.domain.hi[2], 41)
        if bool(np.all(model.in_workspace(path("circle", s, [rest[0], rest[1], z], size))))
    ]
    if not ok:
        raise SystemExit("calibration: the default circle fits the shipped model's workspace at no height")
    return np.array([rest[0], rest[1], 0.5 * (min(ok) + max(ok))]), size


def circle_points(n: int = 400, size: float = 0.01) -> np.ndarray:
    """``n`` setpoints (m) evenly along the default circle."""
    from pcr_ros.trajectories import path

    centre, size = default_circle(size)
    return path("circle", np.linspace(0.0, 1.0, n, endpoint=False), centre, size)


# ------------------------------------------------------------------------ the simulated clock
def replay(
    inverse,
    plant,
    *,
    period: float = 4.0,
    cycles: float = 3.0,
    rate_hz: float = RATE_HZ,
    plant_rate_hz: float = 100.0,
    tick_phase: float = 0.005,
    feedforward_time: float = 0.03,
    integral: bool = False,
    latency: float = 0.0,
    publish_on_command: bool | None = None,
    skip_s: float = 1.0,
    centre=None,
    size: float = 0.01,
    hold_lead: bool = True,
    against_path: bool = True,
) -> dict:
    """The open-loop circle on a simulated clock, with exact timing (no ROS, no load).

    ``inverse``: a :class:`pcr_core.inverse_modes.InverseSolver` (what inverse_node runs); ``plant``: a
    :class:`pcr_core.plant.Plant` (what simulator_node runs, noise off). Setpoint k is the circle at
    t_k = k / ``rate_hz`` (s) (with ``hold_lead``, as trajectory_node's default, at t_k + 0.5 /
    ``rate_hz``), stamped t_k; its target is led by the loop's velocity feed-forward
    (:class:`pcr_core.loop_correction.LoopCorrection`, ``feedforward_time`` s, the stamps' clock; with
    ``integral`` also corrected by inverse_node's integral law, default gain and limits, from every
    measurement as it is taken) and answered by the inverse; the command reaches the plant ``latency``
    s later. The plant is stepped at
    each command and at ``plant_rate_hz`` from ``tick_phase`` s on, and measured as simulator_node
    measures it (``publish_on_command`` None): on its ticks only when it has a lag or a delay and
    ``plant_rate_hz`` > 0, else at each command; True adds a measurement at each command to the ticks
    (simulator_node before its measurements ran on the plant's clock). Every measurement carries the
    tag of the command it shows (:meth:`Plant.step`) and is paired with that setpoint, as the
    evaluation pairs stamps. The integral steps on each measurement as inverse_node does: with
    ``against_path`` (simulator_node's ``platform_position_sampled``) stamped with the instant it shows
    (:meth:`LoopCorrection.measure_sampled`), else paired by its command's stamp
    (:meth:`LoopCorrection.measure`).

    Returns the arrays (after ``skip_s``): ``time`` (n,) s, ``target`` (n, 3) m (the paired setpoint),
    ``error`` (n, 3) m (noise-free position - paired setpoint),
    ``age`` (n,) s since the paired command reached the plant, ``path_error`` (n, 3) m (noise-free
    position - the circle at t_k + age: trajectory_node's error against the path), ``tangent`` (n, 3)
    the unit direction of motion at the setpoint, ``speed`` m/s; and ``commands``, ``largest_step_n``
    (the largest tension change between two commands, N, against inverse_node's slew limit).
    """
    from pcr_core.inverse_modes import Unreachable
    from pcr_core.loop_correction import CorrectionSettings, LoopCorrection
    from pcr_ros.trajectories import path

    if centre is None:
        centre, size = default_circle(size)
    control = LoopCorrection(
        CorrectionSettings(
            feedback_enabled=integral,
            integral_gain=20.0,
            integral_limit=0.01,
            feedback_timeout=0.5,
            measurement_gate=0.02,
            orientation_integral_limit=0.05,
            feedforward_time=feedforward_time,
        )
    )
    n_cmd = int(round(cycles * period * rate_hz))
    t_cmd = np.arange(n_cmd) / rate_hz
    lead = 0.5 / rate_hz if hold_lead else 0.0
    targets = path("circle", (t_cmd + lead) / period, centre, size)
    eps = 1e-6
    s_cmd = t_cmd / period
    tangent = path("circle", s_cmd + eps, centre, size) - path("circle", s_cmd - eps, centre, size)
    speed = np.linalg.norm(tangent, axis=1) / (2 * eps * period)
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    first = inverse.solve(control.correct(targets[0], t_cmd[0], True).target).tensions
    plant.reset(first)
    if publish_on_command is None:  # as simulator_node: a plant with dynamics is measured on its clock
        publish_on_command = not (plant_rate_hz > 0 and plant.has_dynamics)
    events = [(t + latency, 0, k) for k, t in enumerate(t_cmd)]
    if plant_rate_hz > 0:
        n_ticks = int((t_cmd[-1] + latency - tick_phase) * plant_rate_hz) + 1
        events += [(tick_phase + j / plant_rate_hz, 1, None) for j in range(max(0, n_ticks))]
    events.sort(key=lambda e: (e[0], e[1]))
    applied = np.full(n_cmd, np.nan)
    rows, previous, largest, refused = [], first, 0.0, 0
    for t, kind, k in events:
        if kind == 0:
            sent = control.correct(targets[k], t_cmd[k], True)
            try:
                tensions = inverse.solve(sent.target, fallback=sent.fallback).tensions
            except Unreachable:  # refused: inverse_node keeps the last command, the plant gets nothing
                refused += 1
                control.unreachable()
                continue
            control.answered(targets[k], key=k, stamp_s=t_cmd[k])
            largest = max(largest, float(np.abs(tensions - previous).max()))
            previous = tensions
            m = plant.step(t, tensions, tag=k)
            applied[k] = t
            if not publish_on_command:
                continue
        else:
            m = plant.step(t, None)
        if not against_path:  # (a no-op without the integral correction)
            control.measure(m.position, m.tag, t)
        elif m.tag is not None:  # the instant shown: its command's stamp + how long it had acted
            control.measure_sampled(m.position, t_cmd[m.tag] + t - applied[m.tag], t)
        if m.tag is not None and t >= skip_s:
            rows.append((t, m.tag, m.true_position))
    tags = np.array([r[1] for r in rows], dtype=int)
    times, shown = np.array([r[0] for r in rows]), np.array([r[2] for r in rows])
    age = times - applied[tags]
    return {
        "time": times,
        "target": targets[tags],
        "error": shown - targets[tags],
        "path_error": shown - path("circle", (t_cmd[tags] + age) / period, centre, size),
        "age": age,
        "tangent": tangent[tags],
        "speed": float(np.median(speed)),
        "tags": tags,
        "commands": n_cmd,
        "refused": refused,
        "largest_step_n": largest,
    }


def zoh_lag_error(age, speed: float, tau: float, hold: float) -> np.ndarray:
    """Along-path error (m) of a measurement ``age`` s after its command reached a first-order lag of
    time constant ``tau`` s, commands held for ``hold`` s, each led by ``tau`` x the path's velocity,
    in the periodic steady state of a path at ``speed`` m/s: ``speed (tau - r exp(-age / tau))`` with
    ``r = hold / (1 - exp(-hold / tau))``. Its mean over a hold is zero (the lead cancels the lag); its
    RMS over a hold is near ``speed hold / sqrt(12)`` (the hold's sawtooth)."""
    if not tau > 0:
        raise ValueError(f"tau must be > 0 s, got {tau}")
    age = np.asarray(age, float)
    r = hold / (1.0 - np.exp(-hold / tau))
    return speed * (tau - r * np.exp(-age / tau))


def replay_stats(run: dict) -> dict:
    """Figures (mm) of a :func:`replay`: the stamp-paired statistics, the along-path (tangential) mean
    and RMS, the rest (radial and vertical) RMS, and the RMS of each setpoint's mean error."""
    err, tan = run["error"], run["tangent"]
    along = np.sum(err * tan, axis=1)
    rest = err - along[:, None] * tan
    per = np.array([err[run["tags"] == k].mean(axis=0) for k in np.unique(run["tags"])])
    return {
        **stats_mm(err),
        "path_rms_mm": float(1e3 * np.sqrt(np.mean(np.sum(run["path_error"] ** 2, axis=1)))),
        "along_mean_mm": float(1e3 * along.mean()),
        "along_rms_mm": float(1e3 * np.sqrt(np.mean(along**2))),
        "across_rms_mm": float(1e3 * np.sqrt(np.mean(np.sum(rest**2, axis=1)))),
        "per_setpoint_rms_mm": float(1e3 * np.sqrt(np.mean(np.sum(per**2, axis=1)))),
        "speed_mm_s": 1e3 * run["speed"],
        "largest_step_n": run["largest_step_n"],
        "refused": run["refused"],
    }


def make_inverse(robot: str = "", model: str | None = None, workspace=None):
    """The inverse facade as inverse_node builds it: physics mode for ``robot`` ('' = uncalibrated), or
    mode ann with ``model``."""
    from pcr_core.inverse_modes import InverseSolver

    if model:
        from pcr_core.learning.model import InverseModel

        return InverseSolver("ann", model=InverseModel.load(model))
    return InverseSolver("physics", robot=make_robot(robot), workspace=workspace)


# ------------------------------------------------------------------------- an ANN's own error
def ann_errors(model_path: str, plant_file: Path, targets: np.ndarray) -> dict:
    """An ANN's tensions for ``targets`` (m) re-simulated: with the statics of the robot it was trained
    for (its own error) and of the plant (bias and clip applied, no lag: the settled open-loop error)."""
    from pcr_core.learning.model import InverseModel
    from pcr_core.plant import Plant

    model = InverseModel.load(model_path)
    tensions, info = model.predict(targets, return_info=True, outside="allow")
    own = model.make_robot().solve_batch(tensions)
    plant = Plant.from_file(plant_file, measurement_noise_std=0.0)
    on_plant = plant.robot.solve_batch(np.clip(tensions + plant.tension_bias, plant.lo, plant.hi))
    return {
        "inside_training_domain": int(np.sum(info["in_workspace"])),
        "own_robot": stats_mm(np.asarray(own.positions) - targets),
        "plant": stats_mm(np.asarray(on_plant.positions) - targets),
        "not_converged": int(np.sum(~np.asarray(own.converged)) + np.sum(~np.asarray(on_plant.converged))),
    }


# ------------------------------------------------------------------------------------ commands
def record(args) -> dict:
    out = Path(args.out)
    if (out / "bag").exists():
        raise SystemExit(f"calibration: {out / 'bag'} exists; choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    if args.plan:
        from pcr_ros.trajectories import load_waypoints

        rows = load_waypoints(args.plan)
        plan = Path(args.plan)
    else:
        points = workspace_points([make_robot(args.robot)], args.n, args.seed)
        rows = dwell_rows(points, args.dwell)
        plan = write_plan(rows, out / "plan.csv")
    log(f"recording {len(rows)} setpoints ({len(rows) / RATE_HZ:.1f} s at {RATE_HZ:g} Hz) on {args.plant}")
    t0 = time.monotonic()
    summary = run_loop(
        out,
        "record",
        {"robot": str(args.plant), "noise_std": args.noise, "seed": args.seed},
        {"mode": "physics", "robot": args.robot, "tension_max": args.tension_max},
        {
            "shape": "waypoints",
            "waypoints_file": str(plan),
            "period": len(rows) / RATE_HZ,
            "rate_hz": RATE_HZ,
            "cycles": 1,
            "bag_path": str(out / "bag"),
        },
    )
    from pcr_core.recordings import read_bag, write_csv
    from pcr_core.recordings import summary as counts

    t1 = time.monotonic()
    samples = read_bag(str(out / "bag"), len(make_robot(args.robot).tension_bounds[0]))
    read_s = time.monotonic() - t1
    csv = write_csv(samples, out / "samples.csv")
    report = {
        "plan": str(plan),
        "setpoints": int(len(rows)),
        **counts(samples),
        "csv": str(csv),
        "bag": str(out / "bag"),
        "startup_s": summary["startup_s"],
        "run_s": summary["run_s"],
        "read_s": round(read_s, 2),
        "total_s": round(time.monotonic() - t0, 1),
    }
    (out / "record.json").write_text(json.dumps(report, indent=1))
    return report


def command_ages(bag: Path) -> tuple[np.ndarray, np.ndarray]:
    """For each stamp-paired ``platform_pose`` (in :func:`pose_errors`' order): its age, s (its log time
    minus that of the first ``tension_state`` carrying its stamp: the command's arrival as the recorder
    saw it, beside the simulator's), and that command's transport, s (the arrival minus the stamp:
    trajectory_node -> inverse_node's solve -> the recorder). NaN where the bag has no such command."""
    from pcr_ros.recording import read_bag

    msgs = read_bag(bag)
    t_log, t_stamp, _ = stamped(msgs, "target_stamped")
    p_log, p_stamp, _ = stamped(msgs, "platform_pose")
    setpoints = set(t_stamp.tolist())
    c_log, c_stamp = (np.array(x, dtype=np.int64) for x in _command_log(msgs))
    arrival = {}
    for log_ns, st in zip(c_log.tolist(), c_stamp.tolist()):
        arrival.setdefault(st, log_ns)
    ok = np.array([st in setpoints for st in p_stamp.tolist()], dtype=bool)
    got = np.array([arrival.get(st, -1) for st in p_stamp[ok].tolist()], dtype=np.int64)
    age = np.where(got >= 0, 1e-9 * (p_log[ok] - got), np.nan)
    transport = np.where(got >= 0, 1e-9 * (got - p_stamp[ok]), np.nan)
    return age, transport


def _command_log(msgs: dict) -> tuple[list, list]:
    from pcr_ros.recording import _topic

    got = _topic(msgs, "tension_state")
    return [t for t, _ in got], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got]


def path_stats(bag: Path, skip_s: float = 0.0, rate_hz: float = RATE_HZ) -> dict:
    """:func:`stats_mm` of a circle run's stamp-paired errors from ``skip_s`` s after its first moving
    setpoint (the waiting and settling at the first point left out: under load the loop can take
    longer than a second to answer), with the along-path (tangential: the
    circle is travelled anticlockwise seen from above) mean and RMS, the RMS across it (radial and
    vertical) and the RMS of each setpoint's mean error (the poses that carry its stamp averaged).
    The loop's timing (:func:`command_ages`): the median age of the poses and transport of the
    commands, ms (the feed-forward leads by the plant's lag only: a transport of d ms puts the path
    d ms x the speed behind), and the RMS over the poses on time (``on_time_rms_mm``, their share
    ``on_time``): those whose command came within half a setpoint period of its stamp and that show it
    less than 1.5 periods after it came (the next command was not late): the loop without the stalls a
    loaded machine adds; the largest gap between two setpoints (ms) and the share of gaps over 1.5
    setpoint periods (``setpoints_late``: trajectory_node itself was late); the setpoint period is
    1 / ``rate_hz``, trajectory_node's rate in that run (Hz)."""
    p_log, k, err, t_log, targets = pose_errors(bag)
    moved = np.flatnonzero(np.any(targets != targets[0], axis=1))  # the run began: the path moves
    t_run = t_log[moved[0]] if len(moved) else t_log[0]
    keep = p_log >= t_run + skip_s * 1e9
    age, transport = (x[keep] for x in command_ages(bag))
    k, err = k[keep], err[keep]
    radial = targets[k] - targets.mean(axis=0)
    radial[:, 2] = 0.0
    radial /= np.linalg.norm(radial, axis=1)[:, None]
    tangent = np.stack([-radial[:, 1], radial[:, 0], np.zeros(len(k))], axis=1)
    along = np.sum(err * tangent, axis=1)
    across = err - along[:, None] * tangent
    per = np.array([err[k == i].mean(axis=0) for i in np.unique(k)])
    known = np.isfinite(age)
    hold = 1.0 / rate_hz
    on_time = known & (transport <= 0.5 * hold) & (age <= 1.5 * hold)
    running = t_log[t_log >= t_run + skip_s * 1e9]
    gaps = 1e-9 * np.diff(running)  # between setpoints, as the recorder in trajectory_node logged them
    return {
        **stats_mm(err),
        "along_mean_mm": float(1e3 * along.mean()),
        "along_rms_mm": float(1e3 * np.sqrt(np.mean(along**2))),
        "across_rms_mm": float(1e3 * np.sqrt(np.mean(np.sum(across**2, axis=1)))),
        "per_setpoint_rms_mm": float(1e3 * np.sqrt(np.mean(np.sum(per**2, axis=1)))),
        "age_ms_p50": float(1e3 * np.median(age[known])),
        "transport_ms_p50": float(1e3 * np.median(transport[known])),
        "on_time": float(on_time.mean()),
        "on_time_rms_mm": float(1e3 * np.sqrt(np.mean(np.sum(err[on_time] ** 2, axis=1)))),
        "setpoint_gap_ms_max": float(1e3 * gaps.max()) if len(gaps) else None,
        "setpoints_late": float(np.mean(gaps > 1.5 * hold)) if len(gaps) else None,
    }


CIRCLES = (
    ("circle", 4.0, False),  # the default circle, open loop
    ("circle_fast_integral", 2.0, True),  # twice as fast, with the integral correction
)


def recorded_path_stats(bag: Path, key: str, rate_hz: float = RATE_HZ) -> dict:
    """The error against the path over every ``platform_position_sampled`` the bag recorded
    (:func:`bag_path_errors`; the recorder's subscription is reliable with a deep queue, while
    trajectory_node's own ``path_rms_mm`` counts the samples its keep-last ``qos_depth`` subscription
    took: after a stall of trajectory_node only the latest of those that queued), mm, of circle run
    ``key`` of :data:`CIRCLES` played at ``rate_hz`` (Hz)."""
    period = next(p for k, p, _ in CIRCLES if k == key)
    norm = 1e3 * np.linalg.norm(bag_path_errors(bag, period, rate_hz=rate_hz)["error"], axis=1)
    return {
        "recorded_path_rms_mm": round(float(np.sqrt(np.mean(norm**2))), 4),
        "recorded_path_max_mm": round(float(norm.max()), 4),
        "recorded_path_samples": int(norm.size),
    }


def circle_stats(bag: Path, key: str, rate_hz: float = RATE_HZ) -> dict:
    """:func:`path_stats` and :func:`recorded_path_stats` of circle run ``key``'s bag, the run played at
    trajectory_node's ``rate_hz`` (Hz): its hold, on-time test and path phase."""
    return {**path_stats(bag, rate_hz=rate_hz), **recorded_path_stats(bag, key, rate_hz=rate_hz)}


def folder_rate_hz(out: Path) -> float:
    """The circles' setpoint rate (Hz) of the ``evaluate`` folder ``out``, from its report.json
    (``rate_hz``; a folder from before ``--rate-hz``, or without a report yet, ran at the default)."""
    try:
        kept = json.loads((out / "report.json").read_text())
    except FileNotFoundError:
        return RATE_HZ
    except (OSError, ValueError) as exc:
        raise SystemExit(f"calibration: {out / 'report.json'}: cannot read it ({exc})") from None
    return float(kept.get("rate_hz", RATE_HZ))


def evaluate(args) -> dict:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robots = dict(r.split("=", 1) for r in args.robots)
    anns = dict(a.split("=", 1) for a in args.ann)
    models = dict(m.split("=", 1) for m in args.model)  # inverse_node needs a model for its robot
    runs = []
    for name, robot in robots.items():
        extra = {"model_path": models[name]} if name in models else {}
        runs.append((name, {"mode": "physics", "robot": robot, **extra}))
    runs += [(name, {"mode": "ann", "model_path": model}) for name, model in anns.items()]
    keys = [k for k in RUNS if k in args.runs]
    taken = [f"{n}_{k}_bag" for n, _ in runs for k in keys if (out / f"{n}_{k}_bag").exists()]
    if taken and not args.resume:
        raise SystemExit(
            f"calibration: {out} holds runs already ({', '.join(taken)}); choose a new --out, or --resume "
            "to keep them and run the others"
        )
    kept_rate = folder_rate_hz(out)
    if args.resume and (taken or (out / "report.json").exists()) and kept_rate != args.rate_hz:
        raise SystemExit(
            f"calibration: {out} holds runs at rate_hz {kept_rate:g}, not {args.rate_hz:g}; resume with "
            "that --rate-hz, or choose a new --out"
        )
    t_start = time.monotonic()
    plant = plant_robot(Path(args.plant))
    everyone = [plant, *(make_robot(r) for r in robots.values())]
    points = workspace_points(everyone, args.points, args.seed, 1e-3)
    plan = write_plan(dwell_rows(points, args.dwell), out / "heldout.csv")
    n_rows = len(points) * max(2, int(round(args.dwell * RATE_HZ)))
    sim = {"robot": str(args.plant), "noise_std": 0.0}
    lag, rate = args.lag, args.rate_hz
    report = {
        "plant": str(args.plant),
        "heldout_points": int(len(points)),
        "feedforward_time_s": lag,
        "rate_hz": rate,  # trajectory_node's on the circles (the held-out plan plays at its default)
    }
    if args.resume and (out / "report.json").exists():  # the runs kept, with their figures and load
        kept = json.loads((out / "report.json").read_text())
        report.update({k: v for k, v in kept.items() if isinstance(v, dict) and "inverse" in v})
    for name, inv in runs:
        r = report.setdefault(name, {"inverse": inv})
        for key in keys:
            load0 = os.getloadavg()[0]
            bag = out / f"{name}_{key}_bag"
            if bag.exists():  # --resume: the figures of the run already made
                got = _settled(bag) if key == "heldout" else circle_stats(bag, key, rate)
                r[key] = {**r.get(key, {}), **got}
                r[key].setdefault("load_1min", [None, None])
                log(f"{name} {key}: kept from {bag}")
                continue
            try:
                if key == "heldout":
                    r[key] = _heldout(out, name, sim, inv, plan, n_rows)
                else:
                    period, integral = next((p, i) for k, p, i in CIRCLES if k == key)
                    r[key] = _circle(out, name, sim, inv, key, period, integral, lag, rate)
            except RuntimeError as exc:  # a run that failed is reported, the others still run
                r[key] = {"error": str(exc).splitlines()[0]}
                if bag.exists():  # not kept by --resume
                    bag.rename(bag.with_name(f"{bag.name}.failed{int(time.time())}"))
                log(f"{name} {key}: FAILED: {r[key]['error']} (node logs in {out})")
            r[key]["load_1min"] = [round(load0, 1), round(os.getloadavg()[0], 1)]
            log(f"{name} {key}: {json.dumps(r[key])}")
            (out / "report.json").write_text(json.dumps(report, indent=1))
    fast = [n for n, _ in runs if (out / f"{n}_circle_fast_integral_bag").exists()]
    if "circle_fast_integral" in keys and fast:
        report["figure"] = str(figure(out, fast, Path(args.figure) if args.figure else None, rate))
    report["wall_time_s"] = round(time.monotonic() - t_start, 1)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    (out / "report.md").write_text(table(report, [n for n, _ in runs]))
    return report


def _circle(
    out: Path,
    name: str,
    sim: dict,
    inv: dict,
    key: str,
    period: float,
    integral: bool,
    lag: float,
    rate_hz: float = RATE_HZ,
) -> dict:
    """One circle run (3 cycles of ``period`` s at trajectory_node's ``rate_hz`` Hz, feed-forward ``lag``
    s, integral correction or not)."""
    extra = {"feedforward_time": lag, "feedback_enabled": integral}
    s = run_loop(
        out,
        f"{name}_{key}",
        sim,
        {**inv, **extra},
        {
            "shape": "circle",
            "period": period,
            "cycles": 3,
            "rate_hz": rate_hz,
            "bag_path": str(out / f"{name}_{key}_bag"),
            "output_csv": str(out / f"{name}_{key}.csv"),
        },
    )
    return {
        **circle_stats(out / f"{name}_{key}_bag", key, rate_hz),
        "trajectory_rms_mm": round(1e3 * s["rms_m"], 4),  # trajectory_node's own figure
        # trajectory_node's stamp-paired RMS / max (on platform_position; rms_mm: the same on platform_pose)
        "model_rms_mm": round(1e3 * s["model_rms_m"], 4) if "model_rms_m" in s else None,
        "model_max_mm": round(1e3 * s["model_max_m"], 4) if "model_max_m" in s else None,
        # trajectory_node's error against the path at the instant each measurement shows
        "path_rms_mm": round(1e3 * s["path_rms_m"], 4) if "path_rms_m" in s else None,
        "path_max_mm": round(1e3 * s["path_max_m"], 4) if "path_max_m" in s else None,
        "run_s": s["run_s"],
        "cpu_s": s["cpu_s"],  # each node's CPU over the run (trajectory_node's start-up left out)
    }


def table(report: dict, names: list[str]) -> str:
    """The evaluation as a markdown table: RMS / median / p95 / max (mm) per run, and the circles'
    along-path mean and per-setpoint RMS, with the load average over each run."""
    head = [
        "| run (inverse_node) | settled, held-out points | circle 4 s, open loop, ff | "
        "circle 2 s, integral + ff |",
        "| --- | --- | --- | --- |",
    ]
    rows = []
    for name in names:
        r = report.get(name, {})
        cells = []
        for key in RUNS:
            c = r.get(key)
            if c is None:
                cells.append("-")
            elif "error" in c:
                cells.append(f"failed: {c['error'][:60]}")
            else:
                text = f"{c['rms_mm']:.3f} / {c['p50_mm']:.3f} / {c['p95_mm']:.3f} / {c['max_mm']:.3f}"
                if c.get("path_rms_mm") is not None:
                    every = c.get("recorded_path_rms_mm")
                    every = "" if every is None else f" (every recorded sample {every:.3f})"
                    text = f"**{c['path_rms_mm']:.3f}** vs path{every}; " + text
                if "along_mean_mm" in c:
                    text += f" (along {c['along_mean_mm']:+.3f}, per setpoint {c['per_setpoint_rms_mm']:.3f}"
                    if "transport_ms_p50" in c:
                        text += f", transport {c['transport_ms_p50']:.0f} ms"
                    if "on_time_rms_mm" in c:
                        text += f", on time {c['on_time_rms_mm']:.3f} ({100 * c['on_time']:.0f} %)"
                    text += ")"
                cpu = c.get("cpu_s") or {}
                if cpu and None not in cpu.values():
                    text += f", CPU {sum(cpu.values()):.1f} s"
                cells.append(f"{text}, load {c['load_1min'][0]:g}-{c['load_1min'][1]:g}")
        mode = r.get("inverse", {}).get("mode", "?")
        rows.append(f"| {name} ({mode}) | " + " | ".join(cells) + " |")
    foot = (
        f"\nvs path: trajectory_node's RMS error against the path at the instant each measurement "
        f"shows (platform_position_sampled), mm (every recorded sample: the same from the bag, with those "
        f"trajectory_node's keep-last subscription dropped after a stall); then "
        f"RMS / median / p95 / max of the stamp-paired error on platform_pose, mm; along: the mean "
        f"along the path; per setpoint: the RMS of each setpoint's mean error; transport: the median "
        f"time from a setpoint's stamp to its command's arrival (not led by the feed-forward); on time: "
        f"the RMS over the poses of commands that came and held on time (their share); CPU: the three "
        f"nodes' CPU time over the run (from trajectory_node's start-up done to its exit). "
        f"Circles at rate_hz {report.get('rate_hz', RATE_HZ):g}; "
        f"feedforward_time {report.get('feedforward_time_s')} s; {report.get('wall_time_s', '?')} s in all.\n"
    )
    return "\n".join(head + rows) + "\n" + foot


def _heldout(out: Path, name: str, sim: dict, inv: dict, plan: Path, n_rows: int) -> dict:
    """The held-out points with their dwell, open loop: the settled error statistics."""
    s = run_loop(
        out,
        f"{name}_heldout",
        sim,
        inv,
        {
            "shape": "waypoints",
            "waypoints_file": str(plan),
            "period": n_rows / RATE_HZ,
            "rate_hz": RATE_HZ,  # the plan's rows are counted at this rate
            "cycles": 1,
            "bag_path": str(out / f"{name}_heldout_bag"),
        },
    )
    return {**_settled(out / f"{name}_heldout_bag"), "run_s": s["run_s"]}


def _settled(bag: Path) -> dict:
    """The held-out run's settled statistics: the dwells on the points of its plan (``heldout.csv``)."""
    points = np.unique(np.loadtxt(bag.parent / "heldout.csv", delimiter=",", skiprows=1, ndmin=2), axis=0)
    return stats_mm(settled_errors(bag, points=points))


def report(args) -> dict:
    """The figures of an ``evaluate`` folder again, from the bags it holds (no run), the circles analysed
    at the setpoint rate its report.json records (:func:`folder_rate_hz`); the figure when every name
    has its fast circle."""
    out = Path(args.out)
    rate = folder_rate_hz(out)
    rep = {"rate_hz": rate}
    for name in args.names:
        r = rep[name] = {}
        for key in RUNS:
            bag = out / f"{name}_{key}_bag"
            if bag.exists():
                r[key] = _settled(bag) if key == "heldout" else circle_stats(bag, key, rate)
        if not r:
            raise SystemExit(f"calibration: {out} holds no run of {name} ({name}_<run>_bag)")
    if all((out / f"{n}_circle_fast_integral_bag").exists() for n in args.names):
        rep["figure"] = str(figure(out, args.names, Path(args.figure) if args.figure else None, rate))
    return rep


def ann(args) -> dict:
    """An ANN's own error where ``evaluate`` runs it (no ROS): the default circle's setpoints and the
    held-out points (the same seed and margin as ``evaluate`` with this model's robot and the
    uncalibrated one)."""
    from pcr_core.learning.model import InverseModel

    t0 = time.monotonic()
    model = InverseModel.load(args.model)
    everyone = [plant_robot(Path(args.plant)), model.make_robot(), make_robot("")]
    held = workspace_points(everyone, args.points, args.seed, 1e-3)
    report = {
        "model": str(args.model),
        "robot": model.make_robot().config.name,
        "circle": ann_errors(args.model, Path(args.plant), circle_points(args.n)),
        "heldout": ann_errors(args.model, Path(args.plant), held),
        "load_1min": round(os.getloadavg()[0], 1),
    }
    report["wall_time_s"] = round(time.monotonic() - t0, 1)
    for where in ("circle", "heldout"):
        for on in ("own_robot", "plant"):
            c = report[where][on]
            log(
                f"{where:8s} on {on:9s}: RMS {c['rms_mm']:.3f} / median {c['p50_mm']:.3f} / p95 "
                f"{c['p95_mm']:.3f} / max {c['max_mm']:.3f} mm ({c['n']} targets)"
            )
    return report


#: the simulated-clock runs of ``timing``: (name, period s, integral correction, measurement at commands:
#: None = as simulator_node measures, on the plant's clock; True = also at each command, as it did before)
REPLAYS = (
    ("circle", 4.0, False, None),
    ("circle_at_commands", 4.0, False, True),
    ("circle_fast", 2.0, False, None),  # twice as fast, open loop: what the integral must not worsen
    ("circle_fast_integral", 2.0, True, None),
    ("circle_fast_integral_at_commands", 2.0, True, True),
)


def _numbers(v: str) -> list[float]:
    return [float(x) for x in v.split(",")]


def _rate_hz(v: str) -> float:
    """A setpoint rate, Hz, within trajectory_node's ``rate_hz`` range."""
    try:
        rate = float(v)
    except ValueError:
        rate = float("nan")
    if not 1.0 <= rate <= 2000.0:
        raise argparse.ArgumentTypeError(f"{v!r}: a setpoint rate in [1, 2000] Hz (trajectory_node's range)")
    return rate


def timing(args) -> dict:
    """:func:`replay` of the evaluation's circles (``REPLAYS``) for each robot (physics mode) and ANN,
    at each setpoint rate of ``--rate-hz``, plant rate of ``--plant-rate-hz`` and first tick of
    ``--tick-phase`` (keys suffixed with the values that are not the first of their list)."""
    from pcr_core.plant import Plant

    robots = dict(r.split("=", 1) for r in args.robots)
    anns = dict(a.split("=", 1) for a in args.ann)
    report = {
        "plant": str(args.plant),
        "feedforward_time_s": args.lag,
        "rate_hz": args.rate_hz,
        "plant_rate_hz": args.plant_rate_hz,
        "tick_phase_s": args.tick_phase,
        "integral_law": args.law,
    }
    t0 = time.monotonic()
    fast = {}
    grid = [
        (rate, plant_rate, phase)
        for rate in args.rate_hz
        for plant_rate in args.plant_rate_hz
        for phase in args.tick_phase
    ]
    for name, spec in [*((n, ("", r)) for n, r in robots.items()), *((n, (m, "")) for n, m in anns.items())]:
        inverse = make_inverse(robot=spec[1], model=spec[0] or None)
        r = report[name] = {}
        for rate, plant_rate, phase in grid:
            suffix = "".join(
                f"_{label}{v * scale:g}{unit}"
                for label, v, first, scale, unit in (
                    ("", rate, args.rate_hz[0], 1, "Hz"),
                    ("plant", plant_rate, args.plant_rate_hz[0], 1, "Hz"),
                    ("tick", phase, args.tick_phase[0], 1e3, "ms"),
                )
                if v != first
            )
            for key, period, integral, on_command in REPLAYS:
                if key not in args.runs:
                    continue
                inverse.reset()
                plant = Plant.from_file(Path(args.plant), measurement_noise_std=0.0)
                run = replay(
                    inverse,
                    plant,
                    period=period,
                    cycles=args.cycles,
                    rate_hz=rate,
                    plant_rate_hz=plant_rate,
                    tick_phase=phase,
                    feedforward_time=args.lag,
                    integral=integral,
                    latency=args.latency,
                    publish_on_command=on_command,
                    against_path=args.law == "path",
                )
                key += suffix
                r[key] = replay_stats(run)
                if key == "circle_fast_integral":
                    fast[name] = run
                c = r[key]
                log(
                    f"{name:14s} {key:40s} vs path {c['path_rms_mm']:.3f}, RMS {c['rms_mm']:.3f} / median "
                    f"{c['p50_mm']:.3f} / max "
                    f"{c['max_mm']:.3f} mm, along mean {c['along_mean_mm']:+.3f} "
                    f"rms {c['along_rms_mm']:.3f}, across {c['across_rms_mm']:.3f}, "
                    f"per setpoint {c['per_setpoint_rms_mm']:.3f}"
                )
    if args.figure and fast:
        report["figure"] = str(replay_figure(fast, Path(args.figure)))
    report["load_1min"] = round(os.getloadavg()[0], 1)
    report["wall_time_s"] = round(time.monotonic() - t0, 1)
    return report


def _finish_error_figure(fig, ax, path: Path, norms: list, notes: list | None = None) -> Path:
    """Side-by-side runs (columns; row 0 the path, row 1 the error): each error panel titled with the
    RMS and max of its run's errors ``norms[j]`` (mm) and ``notes[j]``, one shared error scale, grids;
    saved to ``path``."""
    from pcr_core.figures import save_figure

    for a, norm, note in zip(ax[1], norms, notes or [""] * len(norms)):
        a.set_title(f"RMS {np.sqrt(np.mean(norm**2)):.3f} mm, max {norm.max():.3f} mm{note}")
    for a in ax.ravel():
        a.grid(alpha=0.3)
    ymax = max(a.get_ylim()[1] for a in ax[1])
    for a in ax[1]:
        a.set_ylim(0, ymax)
    return save_figure(fig, path, dpi=100)


def replay_figure(runs: dict, path: Path) -> Path:
    """Side by side per run of :func:`replay` (the fast circle with the integral correction on the
    simulated clock): top view and the error against the path (the criterion's measure) over time."""
    from pcr_core.figures import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(2, len(runs), figsize=(5.5 * len(runs), 8), squeeze=False)
    norms = []
    for j, (name, run) in enumerate(runs.items()):
        target, err = run["target"] * 1e3, run["error"] * 1e3
        a = ax[0, j]
        a.plot(target[:, 0], target[:, 1], "k--", lw=1, label="target")
        a.plot(target[:, 0] + err[:, 0], target[:, 1] + err[:, 1], "C0", lw=1, label="platform")
        a.set(xlabel="x [mm]", ylabel="y [mm]", title=f"{name}: 10 mm circle, 2 s, integral on")
        a.axis("equal")
        a.legend(loc="upper right", fontsize=8)
        a = ax[1, j]
        norm = np.linalg.norm(run["path_error"] * 1e3, axis=1)
        t = run["time"] - run["time"][0]
        window = t <= 0.2  # ten setpoints: the hold's sawtooth is a band on a longer axis
        a.plot(t[window], norm[window], "C3.-", lw=0.8, ms=4)
        norms.append(norm)
        a.set(
            xlabel="time [s] (simulated clock; the first 0.2 s of the run shown)",
            ylabel="|error| [mm] (against the path at the instant shown)",
        )
    return _finish_error_figure(fig, ax, path, norms)


def figure(out: Path, names: list[str], path: Path | None, rate_hz: float = RATE_HZ) -> Path:
    """Side by side per robot: the fast circle with the integral correction over ROS (played at
    ``rate_hz`` Hz), top view and the error against the path at each sample's instant over time
    (:func:`bag_path_errors`: what trajectory_node's ``path_rms_mm`` measures), the stamp-paired RMS
    against the held setpoint named in each title beside it."""
    from pcr_core.figures import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(2, len(names), figsize=(5.5 * len(names), 8.4), squeeze=False)
    norms, notes = [], []
    for j, name in enumerate(names):
        bag = out / f"{name}_circle_fast_integral_bag"
        period, cycles = next((p, 3.0) for k, p, _ in CIRCLES if k == "circle_fast_integral")
        got = bag_path_errors(bag, period, cycles, rate_hz)
        a = ax[0, j]
        ring = got["path"] * 1e3
        a.plot(ring[:, 0], ring[:, 1], "k--", lw=1, label="path")
        reached = (got["path"] + got["error"]) * 1e3
        a.plot(reached[:, 0], reached[:, 1], "C0", lw=1, label="platform (platform_position_sampled)")
        a.set(xlabel="x [mm]", ylabel="y [mm]", title=f"{name}: 10 mm circle, 2 s, integral on")
        a.axis("equal")
        a.legend(loc="center", fontsize=8)
        a = ax[1, j]
        norm = np.linalg.norm(got["error"], axis=1) * 1e3
        a.plot(1e-9 * (got["stamp_ns"] - got["t0_ns"]), norm, "C3", lw=1)
        norms.append(norm)
        paired = path_stats(bag, rate_hz=rate_hz)["rms_mm"]
        notes.append(f"\n(stamp-paired vs the held setpoint: RMS {paired:.3f} mm)")
        a.set(
            xlabel="time [s] (the sample's stamp: the instant it shows)",
            ylabel="|error| [mm] against the path at the sample's instant",
        )
        log(
            f"{name} circle_fast_integral figure: vs path RMS {np.sqrt(np.mean(norm**2)):.4f} mm over "
            f"{norm.size} samples (from the bag)"
        )
    fig.suptitle(
        "Over ROS: each platform_position_sampled point against the path at its stamp (trajectory_node's "
        "path_rms_mm)",
        fontsize=10,
    )
    return _finish_error_figure(fig, ax, path or out / "fast_circle.png", norms, notes)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record calibration data on the plant")
    r.add_argument("--out", required=True)
    r.add_argument("--plan", default=None, help="waypoints CSV (pcr calibrate plan); default: random")
    r.add_argument("--n", type=int, default=150, help="random plan: points (default 150)")
    r.add_argument("--dwell", type=float, default=0.8, help="random plan: dwell per point, s (0.8)")
    r.add_argument("--robot", default="", help="the robot inverse_node drives ('' = uncalibrated)")
    r.add_argument("--noise", type=float, default=5e-5, help="platform_position noise, m (5e-5)")
    r.add_argument(
        "--tension-max",
        type=float,
        default=19.0,
        help="inverse_node tension_max, N (default 19: 1 N below the bound, so that a tendon's bias "
        "never pushes a command past the bound, where the plant clips and the model does not)",
    )
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--plant", default=str(PLANT))
    e = sub.add_parser("evaluate", help="open-loop and integral runs of robots on the plant")
    e.add_argument("robots", nargs="+", metavar="NAME=ROBOT", help="ROBOT: robot file or '' (uncalibrated)")
    e.add_argument("--ann", action="append", default=[], metavar="NAME=MODEL", help="also an ANN model")
    e.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=MODEL",
        help="model_path of robot NAME's inverse_node (it refuses a model trained for another robot)",
    )
    e.add_argument("--out", required=True)
    e.add_argument("--points", type=int, default=20, help="held-out points (default 20)")
    e.add_argument("--dwell", type=float, default=0.6)
    e.add_argument("--seed", type=int, default=1234, help="held-out points' seed (not the plan's)")
    e.add_argument("--lag", type=float, default=0.03, help="feedforward_time = the plant's lag, s (0.03)")
    e.add_argument("--plant", default=str(PLANT))
    e.add_argument("--figure", default=None, help="figure path (default OUT/fast_circle.png)")
    e.add_argument(
        "--rate-hz",
        type=_rate_hz,
        default=RATE_HZ,
        help=f"trajectory_node's rate_hz on the circles, Hz (default {RATE_HZ:g}, its default; recorded "
        "in report.json, read back by report)",
    )
    e.add_argument(
        "--resume", action="store_true", help="keep the runs OUT holds already (their figures from the bags)"
    )
    e.add_argument(
        "--runs",
        type=lambda v: v.split(","),
        default=list(RUNS),
        help=f"comma-separated subset of {','.join(RUNS)} (default all; the figure needs the last)",
    )
    f = sub.add_parser("report", help="the figures of an evaluate folder again, from its bags")
    f.add_argument("names", nargs="+", metavar="NAME")
    f.add_argument("--out", required=True)
    f.add_argument("--figure", default=None)
    a = sub.add_parser(
        "ann", help="an ANN's own error on the default circle and the held-out points (no ROS)"
    )
    a.add_argument("model", help="model file or directory (pcr train --out)")
    a.add_argument("--n", type=int, default=400, help="setpoints along the circle (default 400)")
    a.add_argument("--points", type=int, default=20, help="held-out points (default 20, as evaluate)")
    a.add_argument("--seed", type=int, default=1234, help="held-out points' seed (default 1234, as evaluate)")
    a.add_argument("--plant", default=str(PLANT))
    t = sub.add_parser("timing", help="the open-loop circle on a simulated clock (no ROS)")
    t.add_argument("robots", nargs="*", metavar="NAME=ROBOT", help="ROBOT: robot file or '' (uncalibrated)")
    t.add_argument("--ann", action="append", default=[], metavar="NAME=MODEL", help="also an ANN model")
    t.add_argument("--plant", default=str(PLANT))
    t.add_argument("--lag", type=float, default=0.03, help="feedforward_time, s (0.03: the plant's lag)")
    t.add_argument("--cycles", type=float, default=3.0)
    t.add_argument("--rate-hz", type=_numbers, default=[RATE_HZ], help="setpoint rates, Hz (comma-separated)")
    t.add_argument(
        "--plant-rate-hz", type=_numbers, default=[100.0], help="simulator_node's plant_rate_hz (100; a list)"
    )
    t.add_argument(
        "--tick-phase",
        type=_numbers,
        default=[0.005],
        help="first plant tick, s after the first command (0.005; a list)",
    )
    t.add_argument(
        "--law",
        choices=("path", "stamp"),
        default="path",
        help="the integral's input: path = platform_position_sampled (default), stamp = platform_position",
    )
    t.add_argument("--latency", type=float, default=0.0, help="setpoint -> plant command delay, s (0)")
    t.add_argument(
        "--runs",
        type=lambda v: v.split(","),
        default=[r[0] for r in REPLAYS],
        help=f"comma-separated subset of {','.join(r[0] for r in REPLAYS)} (default all)",
    )
    t.add_argument("--figure", default=None, help="the fast circles side by side, PNG (default none)")
    args = ap.parse_args(argv)
    commands = {"record": record, "evaluate": evaluate, "report": report, "ann": ann, "timing": timing}
    rep = commands[args.cmd](args)
    print(json.dumps(rep, indent=1))
    if args.cmd == "evaluate":
        print(table(rep, [n for n in rep if isinstance(rep[n], dict) and "inverse" in rep[n]]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
