#!/usr/bin/env bash
# The VQ-LPC row change under the wide randomization (train/params/stage2_task_wide.yaml),
# Stage I included: the demonstrations, Stage I VQ-LPC and the waypoint VQ policy of
# wide_waypoint.sh (the same commands, so an OUT_DIR that recipe filled is reused as it is),
# then the row change's Stage II from that waypoint policy under the wide randomization, with
# models/row_change_vq's settings otherwise.
#
#   train/recipes/wide_row_change.sh OUT_DIR [STEPS]   (from the checkout; `phantom` and
#   `phantom-train` on PATH, or PHANTOM / PHANTOM_TRAIN set to them; STEPS default 1,000,000)
set -euo pipefail
out=${1:?usage: wide_row_change.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
phantom=${PHANTOM:-phantom}
train=${PHANTOM_TRAIN:-phantom-train}
wide=train/params/stage2_task_wide.yaml
mkdir -p "$out"
[ -d "$out/twins" ] || "$train" twins --task-params "$wide" --count 24 --seed 1 --out "$out/twins"
[ -f "$out/nmpc.mcap" ] || "$phantom" sim --expert nmpc --episodes 24 --seed 1 \
  --twin-params "$out"/twins/*.yaml --model-from-twin --out "$out/nmpc.mcap"
[ -f "$out/row_change.mcap" ] || "$phantom" sim --expert row_change --episodes 12 --seed 2 \
  --twin-params "$out"/twins/*.yaml --out "$out/row_change.mcap"
[ -f "$out/vq/decoder.onnx" ] || "$train" stage1 --bags "$out/nmpc.mcap" "$out/row_change.mcap" \
  --out "$out/vq" --variant vq-lpc --seed 1
[ -f "$out/waypoint_vq/actor.json" ] || "$train" stage2 --task waypoint --controller "$out/vq" \
  --ent-coef 0.003 --out "$out/waypoint_vq" --seed 1 --task-params "$wide" --out-of-support-reward -0.02
"$train" stage2 --task row-change --controller "$out/vq" --init-actor "$out/waypoint_vq" \
  --out "$out/row_change_vq" --seed 1 --total-timesteps "$steps" --num-envs 32 --num-steps 64 \
  --target-kl 0.02 --spawn-along-path 0.5 --route-waypoint-reward 0.1 --ent-coef 0.01 \
  --task-params "$wide"
