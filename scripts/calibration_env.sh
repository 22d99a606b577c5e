# The calibration scripts' shared set-up, sourced (never run) by scripts/calibration_demo.sh,
# calibration_figures.sh and calibration_ros_runs.sh:
#
#   ROOT    the repository (this file's folder's parent)
#   PY      the Python that runs scripts/calibration_run.py (PCR_PYTHON, default python)
#   ROBOT   the shipped calibrated robot of the mismatched plant (config/calibrated_mismatch.yaml)
#   calibration_run ARGS...        scripts/calibration_run.py ARGS with PY
#   say MESSAGE...                 "[<script>] MESSAGE (<s since sourced>s, load <1-min load>)" on stderr
#   fresh_out OUT_DIR [TAKEN]      exit 2 with one line when TAKEN (default OUT_DIR) exists, else
#                                  mkdir -p OUT_DIR: a run never mixes its files with an earlier one's
#
# The runs need the environment of CONTRIBUTING.md (the venv, ROS_DOMAIN_ID set to keep them apart
# from other loops on the machine).

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PCR_PYTHON:-python}"
ROBOT="$ROOT/config/calibrated_mismatch.yaml"
_calibration_script="$(basename "${BASH_SOURCE[1]:-$0}" .sh)"
_calibration_start=$(date +%s)

calibration_run() {
    "$PY" "$ROOT/scripts/calibration_run.py" "$@"
}

say() {
    printf '[%s] %s (%ss, load %s)\n' "$_calibration_script" "$*" "$(($(date +%s) - _calibration_start))" \
        "$(cut -d' ' -f1 /proc/loadavg)" >&2
}

fresh_out() {
    local out="$1" taken="${2:-$1}"
    if [ -e "$taken" ]; then
        echo "$_calibration_script: $taken exists; choose a new OUT_DIR" >&2
        exit 2
    fi
    mkdir -p "$out"
}
