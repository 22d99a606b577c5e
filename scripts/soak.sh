#!/usr/bin/env bash
# Soak the closed loop: the three nodes for MINUTES, then a verdict on memory, setpoint rate and gaps.
#
#   scripts/soak.sh MINUTES [--rate HZ] [--feed HZ] [--out DIR]
#
# Runs inverse_node, simulator_node and trajectory_node as separate processes (the installed
# executables, as `ros2 launch` would) in one namespace on a private DDS domain: an endless circle
# (cycles:=0, the launch default) at --rate (default 200) Hz with its CSV streamed to --out, and a
# simulated plant with an actuator lag stepped at --feed (default 2000) Hz between commands (a 2 kHz
# measurement feed; 0 = one measurement per command). A probe node records every target_stamped stamp.
# Every 5 s it samples each node's resident memory (VmRSS, /proc) and the load average.
# After the first 20 % of the run (start-up allocations, at most 60 s) it judges:
#   - every node's RSS flat within 5 MB (max - min over the rest of the run),
#   - the setpoint rate (stamps received by the probe) within 1 % of --rate,
#   - no gap between consecutive setpoint stamps over 50 ms,
# prints the figures with the load average and each node's CPU share and exits 0 (PASS) or 1 (FAIL).
# Files in --out: the trajectory CSV, the node logs, rss.csv (RSS and load every 5 s), setpoints.csv
# (setpoint rate and largest gap per 10 s window) and soak.png (the three over the run).
# It stops by itself: the nodes get SIGINT after MINUTES (SIGKILL if one hangs), and the whole run is
# under `timeout`.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { echo "usage: $0 MINUTES [--rate HZ] [--feed HZ] [--out DIR]" >&2; exit 2; }
[ $# -ge 1 ] || usage
MINUTES="$1"
shift
case "$MINUTES" in '' | *[!0-9.]*) usage ;; esac
PY="${PCR_VENV:-$ROOT/.venv}/bin/python"
[ -x "$PY" ] || { echo "soak: $PY missing: run ./run.sh setup (or set PCR_VENV)" >&2; exit 2; }
export PATH="$(dirname "$PY"):$PATH"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$(dirname "$(dirname "$PY")")}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" MPLBACKEND=Agg
limit="$("$PY" -c "import sys; print(int(float(sys.argv[1]) * 60 + 420))" "$MINUTES")" || usage
cd "$ROOT"
exec timeout -s INT -k 30 "$limit" "$PY" - "$MINUTES" "$@" <<'PYTHON'
import argparse
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pcr_ros.bench.harness import NodeProcess, Probe, random_domain_id

p = argparse.ArgumentParser(prog="soak.sh")
p.add_argument("minutes", type=float)
p.add_argument("--rate", type=float, default=200.0, help="setpoint rate, Hz")
p.add_argument("--feed", type=float, default=2000.0, help="measurement feed (plant_rate_hz), Hz; 0 = on commands")
p.add_argument("--out", type=Path, default=None, help="folder of the run's CSV and logs (default: a temp dir)")
a = p.parse_args()
if not 0 < a.minutes <= 24 * 60 or not 1 <= a.rate <= 2000 or not 0 <= a.feed <= 2000:
    sys.exit("soak: MINUTES in (0, 1440], --rate in [1, 2000], --feed in [0, 2000]")
RSS_FLAT_MB, RATE_TOL, GAP_MAX_S, SAMPLE_S = 5.0, 0.01, 0.050, 5.0
stop = []
signal.signal(signal.SIGINT, lambda *_: stop.append(1))
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))

out = a.out or Path(tempfile.mkdtemp(prefix="pcr_soak_"))
out.mkdir(parents=True, exist_ok=True)
domain, ns = random_domain_id(), "/soak"
probe = Probe(domain, "soak_probe")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

stamps = []
diag = {}
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
probe.node.create_subscription(
    PointStamped, f"{ns}/target_stamped", lambda m: stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec), qos
)


def on_diag(arr):
    for st in arr.status:
        if st.name.startswith(f"{ns}/"):
            diag[st.name.split("/")[2].split(":")[0]] = (st.message, {kv.key: kv.value for kv in st.values})


probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
sim_params = {"actuator_time_constant": 0.03, "plant_rate_hz": a.feed} if a.feed else {}
nodes = {
    "simulator_node": NodeProcess("simulator_node", domain, sim_params, namespace=ns),
    "inverse_node": NodeProcess("inverse_node", domain, namespace=ns),
}
nodes["trajectory_node"] = NodeProcess(
    "trajectory_node",
    domain,
    {"cycles": 0, "rate_hz": a.rate, "period": 4.0, "output_csv": str(out / "soak.csv"), "measurement_timeout": 300.0},
    namespace=ns,
)
print(f"[soak] {a.minutes:g} min at {a.rate:g} Hz, feed {a.feed:g} Hz, domain {domain}, out {out}", flush=True)
ok_start = probe.spin_until(
    lambda: stop or not all(n.alive for n in nodes.values()) or diag.get("trajectory_node", ("",))[0] == "running",
    300,
)
if stop or not ok_start or not all(n.alive for n in nodes.values()):
    for n in nodes.values():
        n.stop()
    print("[soak] FAIL: the loop did not start:", {k: n.log[-2000:] for k, n in nodes.items()})
    sys.exit(1)


def cpu_s(n):
    """User + system CPU time of a node process so far, s (/proc/PID/stat), None if gone."""
    try:
        f = Path(f"/proc/{n.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


cpu0 = {k: cpu_s(n) for k, n in nodes.items()}
t_start, wall_start = time.monotonic(), time.time()
duration = a.minutes * 60.0
settle = min(60.0, 0.2 * duration)
rss = {k: [] for k in nodes}
loads, times = [], []
next_sample = t_start
while not stop and time.monotonic() - t_start < duration and all(n.alive for n in nodes.values()):
    probe.spin_for(min(0.2, max(next_sample - time.monotonic(), 0.0)))
    if time.monotonic() >= next_sample:
        next_sample += SAMPLE_S
        el = time.monotonic() - t_start
        times.append(el)
        loads.append(float(Path("/proc/loadavg").read_text().split()[0]))
        for k, n in nodes.items():
            rss[k].append(n.rss_mb or float("nan"))
        if len(times) % 12 == 1:
            mem = ", ".join(f"{k.split('_')[0]} {v[-1]:.1f}" for k, v in rss.items())
            print(f"[soak] {el / 60:5.1f} min: RSS MB {mem}; load {loads[-1]:.2f}; setpoints {len(stamps)}", flush=True)
alive = {k: n.alive for k, n in nodes.items()}
ran, wall_end = time.monotonic() - t_start, time.time()
cpu1 = {k: cpu_s(n) for k, n in nodes.items()}
probe.spin_for(0.5)
final_diag = dict(diag)
codes = {k: n.stop(30) for k, n in reversed(list(nodes.items()))}
probe.close()

t = np.asarray(times)
steady = t >= settle
st = np.asarray(stamps)
st_steady = st[(st >= wall_start + settle) & (st <= wall_end)]  # setpoint stamps: the node's clock (system time)
lines, passed = [], True


def verdict(ok, text):
    global passed
    passed &= bool(ok)
    lines.append(f"  {'pass' if ok else 'FAIL'}: {text}")


verdict(all(alive.values()), "every node alive for the whole run " + str({k: v for k, v in alive.items() if not v} or ""))
for k, v in rss.items():
    v = np.asarray(v)[steady]
    if v.size >= 2 and np.isfinite(v).all():
        slope = np.polyfit(t[steady], v, 1)[0] * 60.0
        verdict(
            v.max() - v.min() <= RSS_FLAT_MB,
            f"{k} RSS {v[0]:.1f} -> {v[-1]:.1f} MB, range {v.max() - v.min():.2f} MB (<= {RSS_FLAT_MB:g}), "
            f"trend {slope:+.3f} MB/min",
        )
    else:
        verdict(False, f"{k} RSS: too few samples")
if st_steady.size >= 2:
    span = st_steady[-1] - st_steady[0]
    rate = (st_steady.size - 1) / span
    gaps = np.diff(st_steady)
    verdict(abs(rate - a.rate) <= RATE_TOL * a.rate, f"setpoint rate {rate:.2f} Hz (rate_hz {a.rate:g}, +-1 %)")
    verdict(
        gaps.max() <= GAP_MAX_S,
        f"largest setpoint gap {gaps.max() * 1e3:.1f} ms (<= {GAP_MAX_S * 1e3:g}); gaps over 20 ms: "
        f"{int((gaps > 0.020).sum())}, p99 {np.percentile(gaps, 99) * 1e3:.1f} ms",
    )
else:
    verdict(False, "no setpoint stamps received")
summary = {}
log = nodes["trajectory_node"].log
if "summary {" in log:
    summary = json.loads(log.rsplit("summary ", 1)[1].splitlines()[0])
tr = final_diag.get("trajectory_node", ("", {}))[1]
inv = final_diag.get("inverse_node", ("", {}))[1]
ld = np.asarray(loads)
print(f"[soak] {ran / 60:.1f} min, judged after the first {settle:.0f} s; exit codes {codes}")
print(
    f"[soak] load average (1 min) mean {ld.mean():.2f}, min {ld.min():.2f}, max {ld.max():.2f}; "
    f"measurements taken by trajectory_node {(summary.get('samples') or 0) / max(ran, 1e-9):.0f} Hz"
)
print(
    f"[soak] trajectory: {summary.get('samples')} samples, {summary.get('setpoints')} setpoints, RMS "
    f"{(summary.get('rms_m') or float('nan')) * 1e3:.3f} mm, last summary_ms {tr.get('summary_ms')}, "
    f"skipped {tr.get('skipped')}, feedback_timeouts {tr.get('feedback_timeouts')}"
)
print(
    "[soak] inverse: "
    + ", ".join(f"{k} {inv[k]}" for k in ("received", "published", "timed_out", "unreachable", "skipped") if k in inv)
)
print(
    "[soak] CPU (share of one core over the run): "
    + ", ".join(
        f"{k} {100 * (cpu1[k] - cpu0[k]) / ran:.0f} %" if None not in (cpu0[k], cpu1[k]) else f"{k} ?"
        for k in nodes
    )
)
print("\n".join(lines))
print(f"[soak] {'PASS' if passed else 'FAIL'} (CSV and node logs: {out})")
for k, n in nodes.items():
    (out / f"{k}.log").write_text(n.log)
np.savetxt(
    out / "rss.csv",
    np.column_stack([t, ld, *[np.asarray(v) for v in rss.values()]]),
    delimiter=",",
    header="time_s,load1," + ",".join(f"{k}_rss_mb" for k in rss),
    comments="",
    fmt="%.6g",
)
# setpoint rate and largest gap per 10 s window (the probe's stamps), and the figure
win = 10.0
if st.size >= 2:
    edges = wall_start + win * np.arange(int((wall_end - wall_start) // win) + 1)  # full windows only
    idx = np.digitize(st[:-1], edges) - 1
    gaps_all = np.diff(st)
    rows = []
    for w in range(edges.size - 1):
        sel = idx == w
        n_w = int(((st >= edges[w]) & (st < edges[w + 1])).sum())
        rows.append([edges[w] - wall_start, n_w / win, gaps_all[sel].max() * 1e3 if sel.any() else np.nan])
    rows = np.asarray(rows)
    np.savetxt(out / "setpoints.csv", rows, delimiter=",", header="window_start_s,rate_hz,max_gap_ms", comments="", fmt="%.6g")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        for k, v in rss.items():
            ax[0].plot(t / 60, v, label=k)
        ax[0].set_ylabel("RSS, MB")
        ax[0].legend(fontsize=8)
        ax[1].plot(rows[:, 0] / 60, rows[:, 1], ".-", ms=3)
        ax[1].axhspan(a.rate * (1 - RATE_TOL), a.rate * (1 + RATE_TOL), color="g", alpha=0.15, label="+-1 %")
        ax[1].set_ylabel("setpoints / s (10 s windows)")
        ax[1].legend(fontsize=8)
        ax[2].plot(rows[:, 0] / 60, rows[:, 2], ".-", ms=3, label="largest setpoint gap per window, ms")
        ax[2].axhline(GAP_MAX_S * 1e3, color="r", lw=0.8, label="limit")
        ax[2].set_ylabel("ms")
        ax[2].set_xlabel("minutes")
        ax[2].legend(fontsize=8, loc="upper left")
        ax2 = ax[2].twinx()
        ax2.plot(t / 60, ld, "k", lw=0.6)
        ax2.set_ylabel("load average (1 min, black)")
        fig.suptitle(f"soak {a.minutes:g} min, {a.rate:g} Hz, feed {a.feed:g} Hz: {'PASS' if passed else 'FAIL'}")
        fig.tight_layout()
        fig.savefig(out / "soak.png", dpi=110)
        print(f"[soak] figure {out / 'soak.png'}")
    except ImportError:
        pass
csv = out / "soak.csv"
if csv.exists():
    print(f"[soak] CSV {csv}: {csv.stat().st_size / 1e6:.1f} MB")
sys.exit(0 if passed else 1)
PYTHON
