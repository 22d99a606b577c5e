#!/usr/bin/env bash
# The calibrated robot's figures on the mismatched plant in one command (docs/calibration.md, "3. Evaluate"):
#
#   scripts/calibration_figures.sh [OUT_DIR]      (default out/calibration_figures)
#
#   0. the ANN for config/calibrated_mismatch.yaml: MODEL (default out/calibration_ann/model.npz); when it
#      is missing it is made with the documented recipe (pcr generate --mode inverse --n 8000 + pcr train)
#   1. ann       the ANN's own error on the default circle's setpoints and the held-out points (no ROS)
#   2. timing    the open-loop circle on a simulated clock: the loop's floor without load (no ROS)
#   3. evaluate  over ROS, noise-free plant: calibrated (physics), uncalibrated (physics) and the
#                calibrated ANN; held-out points, the default circle open loop with feedforward_time =
#                the lag, the circle twice as fast with the integral correction; the side-by-side figure
#                -> docs/calibration/fast_circle.png (FIGURE=... to write it elsewhere)
#
# Every step prints its table; OUT_DIR keeps the JSON reports, the bags and the node logs. Needs the
# environment of CONTRIBUTING.md (the venv, ROS_DOMAIN_ID set to keep the runs apart from other loops).
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/calibration_env.sh"
OUT="${1:-out/calibration_figures}"
MODEL="${MODEL:-$ROOT/out/calibration_ann/model.npz}"
FIGURE="${FIGURE:-$ROOT/docs/calibration/fast_circle.png}"
fresh_out "$OUT" "$OUT/evaluate"

if [ ! -f "$MODEL" ]; then
    data="$(dirname "$MODEL")/data"
    say "training the ANN for $ROBOT into $(dirname "$MODEL")"
    pcr generate --robot "$ROBOT" --mode inverse --n 8000 --seed 0 --out "$data" --json --no-progress \
        | tee "$OUT/generate.json"
    pcr train "$data" --robot "$ROBOT" --seed 0 --out "$MODEL" --json --no-progress | tee "$OUT/train.json"
fi
say "1. the ANN's own error"
calibration_run ann "$MODEL" | tee "$OUT/ann.json"
say "2. the open-loop circle on a simulated clock"
calibration_run timing "calibrated=$ROBOT" "uncalibrated=" --ann "calibrated_ann=$MODEL" \
    --figure "$(dirname "$FIGURE")/fast_circle_simulated.png" | tee "$OUT/timing.json"
say "3. the runs over ROS"
calibration_run evaluate --out "$OUT/evaluate" "calibrated=$ROBOT" "uncalibrated=" \
    --model "calibrated=$MODEL" --ann "calibrated_ann=$MODEL" --figure "$FIGURE"
say "done: $OUT (figure $FIGURE)"
