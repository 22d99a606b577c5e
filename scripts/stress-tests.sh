#!/usr/bin/env bash
# Run the ROS test files N times in a row under load; print pass counts (issue 20's verdict: 10/10).
#
#   scripts/stress-tests.sh [N] [options] [pytest args...]      (default N = 10)
#
#   -k EXPR         only the tests pytest's -k selects (e.g. -k "cli and send")
#   --tests FILES   the test files (a quoted list or glob; default tests/test_ros_*.py)
#   --heavy CMD     a second heavy process beside the runs: CMD (a shell command, e.g.
#                   "pcr generate --n 2000 --out out/stress/gen.npz") is started with the first run
#                   and started again whenever it ends, until the last run is over
#   --hogs K        CPU hogs (busy loops, nice 0 like any other load); default: one per core; 0 = none
#   --workers K     pytest-xdist workers of each run (one pytest process, whole files per worker,
#                   a DDS domain per worker); default: what ./run.sh test uses (PCR_TEST_WORKERS,
#                   else one per core, at most 4); 1 = one serial pytest process
#   --no-setup      do not call ./run.sh setup: use the interpreter of PCR_VENV, else the active
#                   venv's (a worktree on a shared venv, a colcon install)
#   --keep-going    (default) every run goes to its end; -x among the pytest args stops a run early
#
#   e.g. scripts/stress-tests.sh 3 -x
#        scripts/stress-tests.sh 10 -k "real_time or noise" --tests tests/test_ros_nodes.py
#        scripts/stress-tests.sh 10 --heavy "pcr generate --n 5000 --out out/stress/gen.npz"
#
# The hogs and the heavy command are started before the first run and stopped at the end (also on
# Ctrl-C; the heavy command with its whole process group). Each run is one pytest process (with
# --workers K: K workers in it); a run passes when pytest exits 0. Output: one line per run
# (pass/FAIL with the failed tests, time, load average), then the totals and how often each test
# failed; the logs of failed runs are kept in out/stress/.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,23p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; exit 2; }

N=10
if [ $# -gt 0 ] && [[ "$1" =~ ^[0-9]+$ ]]; then
    N="$1"
    shift
elif [ $# -gt 0 ] && [[ "$1" != -* ]]; then
    echo "usage: $0 [N] [options] [pytest args...] (N: a number of runs, got '$1')" >&2
    exit 2
fi
[ "$N" -ge 1 ] 2>/dev/null || { echo "$0: N must be >= 1, got $N" >&2; exit 2; }

KEXPR="" TESTS="" HEAVY="" HOGS="$(nproc)" SETUP=1 WORKERS="${PCR_TEST_WORKERS:-}"
PYTEST_ARGS=()
while [ $# -gt 0 ]; do
    case "$1" in
        -k) [ $# -ge 2 ] || usage; KEXPR="$2"; shift 2 ;;
        --tests) [ $# -ge 2 ] || usage; TESTS="$2"; shift 2 ;;
        --heavy) [ $# -ge 2 ] || usage; HEAVY="$2"; shift 2 ;;
        --hogs)
            [ $# -ge 2 ] && [[ "$2" =~ ^[0-9]+$ ]] || { echo "$0: --hogs takes a count" >&2; exit 2; }
            HOGS="$2"; shift 2 ;;
        --workers)
            [ $# -ge 2 ] && [[ "$2" =~ ^[1-9][0-9]*$ ]] || { echo "$0: --workers takes a count >= 1" >&2; exit 2; }
            WORKERS="$2"; shift 2 ;;
        --no-setup) SETUP=0; shift ;;
        --keep-going) shift ;;
        -h|--help) usage ;;
        --) shift; PYTEST_ARGS+=("$@"); break ;;
        *) PYTEST_ARGS+=("$1"); shift ;;
    esac
done

if [ "$SETUP" = 1 ]; then
    "$ROOT/run.sh" setup >/dev/null || exit 1
    PY="${PCR_VENV:-$ROOT/.venv}/bin/python"
elif [ -n "${PCR_VENV:-}" ]; then
    PY="$PCR_VENV/bin/python"
else
    PY="$(command -v python)" || { echo "$0: --no-setup: no python on PATH (activate a venv)" >&2; exit 2; }
fi
[ -x "$PY" ] || { echo "$0: no interpreter at $PY" >&2; exit 2; }
export PATH="$(dirname "$PY"):$PATH"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$(dirname "$(dirname "$PY")")}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" MPLBACKEND=Agg
OUT="$ROOT/out/stress"
mkdir -p "$OUT"

if [ -z "$WORKERS" ]; then  # ./run.sh test's default
    WORKERS="$(nproc 2>/dev/null || echo 1)"
    [ "$WORKERS" -gt 4 ] && WORKERS=4
fi
PARALLEL=()
if [ "$WORKERS" -gt 1 ]; then
    "$PY" -c "import xdist" 2>/dev/null \
        || { echo "$0: --workers $WORKERS needs pytest-xdist in $PY (or --workers 1)" >&2; exit 2; }
    PARALLEL=(-n "$WORKERS" --dist loadfile)
fi

cd "$ROOT"
# shellcheck disable=SC2206  # a glob or a list of files, expanded here
FILES=(${TESTS:-tests/test_ros_*.py})
SELECT=()
[ -n "$KEXPR" ] && SELECT=(-k "$KEXPR")

hogs=()
heavy_pid=""
stop_load() {
    for p in "${hogs[@]}"; do kill "$p" 2>/dev/null; done
    [ ${#hogs[@]} -gt 0 ] && wait "${hogs[@]}" 2>/dev/null
    if [ -n "$heavy_pid" ]; then  # its own session: the loop and whatever CMD started
        kill -TERM -- "-$heavy_pid" 2>/dev/null
        sleep 1
        kill -KILL -- "-$heavy_pid" 2>/dev/null
        wait "$heavy_pid" 2>/dev/null
    fi
    hogs=() heavy_pid=""
}
trap 'stop_load; exit 130' INT TERM
for _ in $(seq "$HOGS"); do
    "$PY" -c "while True: pass" &
    hogs+=("$!")
done
if [ -n "$HEAVY" ]; then
    setsid bash -c 'while :; do bash -c "$1"; echo "[stress] heavy command ended ($?), again"; done' \
        _ "$HEAVY" >"$OUT/heavy.log" 2>&1 &
    heavy_pid=$!
fi
what="${FILES[*]}${KEXPR:+ -k \"$KEXPR\"}"
echo "[stress] $N runs of $what ($WORKERS pytest workers) with $HOGS CPU hogs${hogs[*]:+ (pids ${hogs[*]})}${HEAVY:+ and the heavy command \"$HEAVY\" (pid $heavy_pid, log $OUT/heavy.log)}"

passed=0
failures="$OUT/failures.txt"
: >"$failures"
for i in $(seq "$N"); do
    t0=$(date +%s)
    log="$OUT/run_$i.log"
    if "$PY" -m pytest "${FILES[@]}" "${SELECT[@]}" -q -p no:cacheprovider "${PARALLEL[@]}" "${PYTEST_ARGS[@]}" >"$log" 2>&1
    then
        passed=$((passed + 1)); verdict=pass; rm -f "$log"
    else
        failed="$(grep -E '^(FAILED|ERROR) ' "$log" | cut -d' ' -f2 | sort -u)"
        [ -n "$failed" ] && printf '%s\n' "$failed" >>"$failures"
        verdict="FAIL ($(printf '%s ' $failed | head -c 400)log: $log)"
    fi
    echo "[stress] run $i/$N: $verdict, $(( $(date +%s) - t0 )) s, load $(cut -d' ' -f1-3 /proc/loadavg)"
done
stop_load
trap - INT TERM
echo "[stress] passed $passed of $N runs ($HOGS CPU hogs${HEAVY:+, heavy: $HEAVY})"
if [ -s "$failures" ]; then
    echo "[stress] failed tests (runs):"
    sort "$failures" | uniq -c | sort -rn | sed 's/^/[stress]   /'
fi
[ "$passed" -eq "$N" ]
