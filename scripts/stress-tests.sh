#!/usr/bin/env bash
# Run the ROS test files N times in a row with a CPU hog on every core; print pass counts.
#
#   scripts/stress-tests.sh [N] [pytest args...]     (default N = 10; e.g. scripts/stress-tests.sh 3 -x)
#
# The hog is one busy-looping process per core (nice 0, like any other load), started before the
# first run and stopped at the end (also on Ctrl-C). Each run is one pytest process over
# tests/test_ros_*.py; a run passes when pytest exits 0. Output: one line per run (pass/FAIL, time,
# load average) and the totals; the logs of failed runs are kept in out/stress/.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
N="${1:-10}"
[ $# -gt 0 ] && shift
case "$N" in ''|*[!0-9]*) echo "usage: $0 [N] [pytest args...]" >&2; exit 2 ;; esac
"$ROOT/run.sh" setup >/dev/null || exit 1
PY="${PCR_VENV:-$ROOT/.venv}/bin/python"
export PATH="$(dirname "$PY"):$PATH" AMENT_PREFIX_PATH="$(dirname "$(dirname "$PY")")"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" MPLBACKEND=Agg
OUT="$ROOT/out/stress"
mkdir -p "$OUT"

cores="$(nproc)"
hogs=()
stop_hogs() { for p in "${hogs[@]}"; do kill "$p" 2>/dev/null; done; wait "${hogs[@]}" 2>/dev/null; }
trap 'stop_hogs; exit 130' INT TERM
for _ in $(seq "$cores"); do
    "$PY" -c "while True: pass" &
    hogs+=("$!")
done
echo "[stress] $N runs of tests/test_ros_*.py with $cores CPU hogs (pids ${hogs[*]})"

passed=0
cd "$ROOT"
for i in $(seq "$N"); do
    t0=$(date +%s)
    log="$OUT/run_$i.log"
    if "$PY" -m pytest tests/test_ros_*.py -q -p no:cacheprovider "$@" >"$log" 2>&1; then
        passed=$((passed + 1)); verdict=pass; rm -f "$log"
    else
        verdict="FAIL ($(grep -E '^(FAILED|ERROR) ' "$log" | head -3 | tr '\n' ' ')log: $log)"
    fi
    echo "[stress] run $i/$N: $verdict, $(( $(date +%s) - t0 )) s, load $(cut -d' ' -f1-3 /proc/loadavg)"
done
stop_hogs
trap - INT TERM
echo "[stress] passed $passed of $N runs (CPU hog on all $cores cores)"
[ "$passed" -eq "$N" ]
