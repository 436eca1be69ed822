#!/usr/bin/env bash
# The waypoint models under the wide randomization (train/params/stage2_task_wide.yaml), Stage I
# included: demonstrations by the NMPC experts and the row-change heuristic each driving one of
# 24 robots drawn from the same randomization (the NMPC predicting with the robot it drives),
# Stage I LPC and VQ-LPC on them, Stage II on the waypoint task under the wide randomization,
# each step outside the experts' support charged 0.02; the LPC with the last command as an
# input, 600k steps (`models/waypoint_wide` is OUT_DIR/waypoint).
#
#   train/recipes/wide_waypoint.sh OUT_DIR   (from the checkout; `phantom` and `phantom-train`
#   on PATH, or PHANTOM / PHANTOM_TRAIN set to them)
set -euo pipefail
out=${1:?usage: wide_waypoint.sh OUT_DIR}
phantom=${PHANTOM:-phantom}
train=${PHANTOM_TRAIN:-phantom-train}
wide=train/params/stage2_task_wide.yaml
mkdir -p "$out"
"$train" twins --task-params "$wide" --count 24 --seed 1 --out "$out/twins"
"$phantom" sim --expert nmpc --episodes 24 --seed 1 --twin-params "$out"/twins/*.yaml \
  --model-from-twin --out "$out/nmpc.mcap"
"$phantom" sim --expert row_change --episodes 12 --seed 2 --twin-params "$out"/twins/*.yaml \
  --out "$out/row_change.mcap"
"$train" stage1 --bags "$out/nmpc.mcap" "$out/row_change.mcap" --out "$out/lpc" --variant lpc --seed 1
"$train" stage1 --bags "$out/nmpc.mcap" "$out/row_change.mcap" --out "$out/vq" --variant vq-lpc --seed 1
"$train" stage2 --task waypoint --controller "$out/lpc" --out "$out/waypoint" --seed 1 \
  --task-params "$wide" --out-of-support-reward -0.02 --policy-last-action --total-timesteps 600000
"$train" stage2 --task waypoint --controller "$out/vq" --ent-coef 0.003 --out "$out/waypoint_vq" \
  --seed 1 --task-params "$wide" --out-of-support-reward -0.02
