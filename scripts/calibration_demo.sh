#!/usr/bin/env bash
# Issue 17's workflow on the simulated mismatched plant (config/plant_mismatch.yaml), as a user runs it:
#
#   scripts/calibration_demo.sh [OUT_DIR]      (default out/calibration)
#
#   1. plan     `pcr calibrate plan` (when installed; else 150 random targets in the uncalibrated
#               robot's workspace), each target repeated for a 0.8 s dwell at trajectory_node's 50 Hz
#   2. record   simulator_node (the plant, 0.05 mm noise on platform_position) <- inverse_node (physics
#               mode, the uncalibrated robot) <- trajectory_node playing the plan with bag_path; the
#               settled samples (pcr_core.recordings) -> OUT/record/samples.csv
#   3. fit      `pcr calibrate fit` (when installed): E, the nine tension biases and the platform mass
#               -> OUT/calibrated.yaml; then the ANN for it (pcr generate --mode inverse, ANN_N targets,
#               default 8000, + pcr train): inverse_node takes a robot file only with a model trained for it
#   4. evaluate open loop (held-out points, the default circle with feedforward_time = the lag) and
#               with the integral correction on the circle twice as fast, calibrated vs uncalibrated
#               -> OUT/evaluate/report.json and fast_circle.png
#
# Needs the set-up venv (./run.sh setup) and, for ROS, the environment of CONTRIBUTING.md; the nodes run
# on ROS_DOMAIN_ID (set it to keep the runs apart from other loops on this machine).
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/calibration_env.sh"
OUT="${1:-out/calibration}"
mkdir -p "$OUT"

plan_args=()
if pcr calibrate plan --help >/dev/null 2>&1; then
    say "excitation plan: pcr calibrate plan"
    pcr calibrate plan --robot accurate --n 150 --out "$OUT/plan.csv"
    plan_args=(--plan "$OUT/plan.csv")
else
    say "pcr calibrate plan is not installed: a random workspace plan"
fi
say "recording"
calibration_run record --out "$OUT/record" "${plan_args[@]}"

robots=("uncalibrated=")
if pcr calibrate fit --help >/dev/null 2>&1; then
    say "fitting"
    # the starting robot: the nominal one with gravity on (a platform mass acts only with gravity)
    printf 'preset: accurate\ngravity: [0.0, 0.0, -9.81]\n' >"$OUT/start.yaml"
    pcr calibrate fit "$OUT/record/bag" --robot "$OUT/start.yaml" \
        --params 'youngs_modulus,tension_bias[*],platform_mass' --out "$OUT/calibrated.yaml" --json \
        | tee "$OUT/fit.json"
    # inverse_node takes a robot file only with a model trained for it (in every mode): retrain
    # the well-posed recipe (docs/calibration.md, "4. Retrain the ANN"): physics-inverse labels
    say "retraining the ANN for the calibrated robot (${ANN_N:-8000} physics-inverse labels)"
    pcr generate --robot "$OUT/calibrated.yaml" --mode inverse --n "${ANN_N:-8000}" --seed 0 \
        --out "$OUT/ann_data" --json --no-progress >"$OUT/generate.json"
    pcr train "$OUT/ann_data" --robot "$OUT/calibrated.yaml" --seed 0 --out "$OUT/ann_model" --json \
        --no-progress >"$OUT/train.json"
    robots=("calibrated=$OUT/calibrated.yaml" "${robots[@]}"
        --model "calibrated=$OUT/ann_model/model.npz" --ann "calibrated_ann=$OUT/ann_model/model.npz")
else
    say "pcr calibrate fit is not installed: evaluating the uncalibrated robot only"
fi
say "evaluating ${robots[*]}"
calibration_run evaluate --out "$OUT/evaluate" "${robots[@]}"
say "done: $OUT"
