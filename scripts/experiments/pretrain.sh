#!/usr/bin/env bash
# The pretraining checkpoint `models/pretrain`, step by step and resumable like
# headline.sh (the same step machinery, scripts/experiments/steps.sh):
#   datagen of the 20 pretraining tasks (the libero_spatial, libero_object and libero_goal tasks
#   outside LIBERO-Core, so every Core scene is in it; scripted experts, DART-recorded with
#   --seed 11 and --dart 0.25 like the Core data; --max-attempts 12 because the top-drawer bowl's
#   expert succeeds about half the time (43 rollouts for 20 demos), and 6 failures in a row would
#   give the task up) -> `train --config configs/pretrain.toml` (the Core recipe, from scratch)
#   -> a closed-loop evaluation of its last checkpoint on the
#   pretraining tasks (EPISODES official init states each, seed 0) -> `vla export` of that
#   checkpoint with its evaluation into OUT.
# The paper fine-tunes miniVLA pretrained on LIBERO-90; our paper configs train from scratch (the
# recipe that reached 78-83 % on LIBERO-Core), so this checkpoint is for fine-tuning experiments:
#   train --config configs/lt.toml --set train.init_from=models/pretrain --set train.out=runs/lt_ft
#
# configs/campaign/pretrain.toml is the same with the defaults, as a campaign file
# (`vla campaign run configs/campaign/pretrain.toml`, docs/guide/campaign.md).
#
# Usage: scripts/experiments/pretrain.sh            # run (or continue) every step
#        DRY_RUN=1 scripts/experiments/pretrain.sh  # print each step and whether it would run
# Environment: STATE (default runs/headline-pretrain), VLA (default target/release/vla),
# COUNTS (demos per task, default 10: 200 demos), EPISODES (per task, default 10: 200 episodes),
# OUT (default models/pretrain), NOTES (a markdown file for the export's README, e.g. how the
# run went), FORCE=1 (replace an existing OUT; without it the export step fails and leaves OUT
# as it is). Each step's wall time and machine go to $STATE/timings.jsonl.
set -euo pipefail
cd "$(dirname "$0")/../.."
STATE=${STATE:-runs/headline-pretrain}
source scripts/experiments/steps.sh

CFG=configs/pretrain.toml
ROOT=$(config_str "$CFG" root)
RUN=$(train_out "$CFG")
OUT=${OUT:-models/pretrain}
[ -n "$ROOT" ] && [ -n "$RUN" ] || { echo "$CFG: no data.root or train.out" >&2; exit 2; }
EXPORT_ARGS=(export --checkpoint "$RUN/last" --out "$OUT" --eval "$RUN/eval")
if [ -n "${NOTES:-}" ]; then EXPORT_ARGS+=(--notes "$NOTES"); fi
if [ "${FORCE:-0}" = 1 ]; then EXPORT_ARGS+=(--force); fi

step datagen:pretrain "$VLA" datagen --tasks pretrain --counts "${COUNTS:-10}" --out "$ROOT" --workers 2 --fast-render --seed 11 --dart 0.25 --max-attempts 12
step train:pretrain   train_run "$CFG"
step eval:pretrain    "$VLA" eval --checkpoint "$RUN/last" --out "$RUN/eval" --episodes "${EPISODES:-10}" --seeds 0 --workers 2
step export:pretrain  "$VLA" "${EXPORT_ARGS[@]}"
