#!/usr/bin/env bash
# Issue 17's over-ROS criteria, repeated: N runs of the default circle (open loop, feedforward_time = the
# plant's lag) and the circle twice as fast with the integral correction, calibrated and uncalibrated,
# on the mismatched plant (docs/calibration.md, "3. Evaluate"), then one table of every run:
#
#   scripts/calibration_ros_runs.sh [N] [OUT_DIR]      (default 3, out/calibration_ros_runs)
#
# Each run is `scripts/calibration_run.py evaluate --runs circle,circle_fast_integral` in OUT_DIR/run_<i>
# (bags, node logs, report.json with the load average over each run). The table: trajectory_node's RMS
# against the path (path_rms_mm, the criterion's measure), the same over every sample the bag recorded
# (recorded_path_rms_mm) and the stamp-paired RMS against the held setpoint, mm, with the 1-minute load
# averages. Needs the environment of CONTRIBUTING.md (ROS_DOMAIN_ID set).
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/calibration_env.sh"
N="${1:-3}"
OUT="${2:-out/calibration_ros_runs}"
fresh_out "$OUT"
for i in $(seq 1 "$N"); do
    say "run $i of $N"
    calibration_run evaluate --out "$OUT/run_$i" "calibrated=$ROBOT" "uncalibrated=" \
        --runs circle,circle_fast_integral >"$OUT/run_$i.log" 2>&1
done
"$PY" - "$OUT" "$N" <<'PYEOF'
import json
import sys
from pathlib import Path

out, n = Path(sys.argv[1]), int(sys.argv[2])
print("| run | calibrated circle 4 s | uncalibrated circle 4 s | calibrated 2 s + integral | uncalibrated "
      "2 s + integral |")
print("| --- | --- | --- | --- | --- |")
for i in range(1, n + 1):
    rep = json.loads((out / f"run_{i}" / "report.json").read_text())
    cells = []
    runs = [(name, key) for key in ("circle", "circle_fast_integral") for name in ("calibrated", "uncalibrated")]
    for name, key in runs:
        c = rep.get(name, {}).get(key, {})
        if "rms_mm" not in c:
            cells.append(f"failed: {c.get('error', '?')[:40]}")
            continue
        path = c.get("path_rms_mm")
        path = "-" if path is None else f"**{path:.3f}**"
        load = "-".join(f"{x:g}" for x in c.get("load_1min", []))
        every = c.get("recorded_path_rms_mm")
        every = "" if every is None else f"every recorded sample {every:.3f}; "
        cells.append(f"{path} vs path ({every}{c['rms_mm']:.3f} stamp-paired), load {load}")
    print(f"| {i} | " + " | ".join(cells) + " |")
PYEOF
