#!/usr/bin/env bash
# The pretraining checkpoint `models/pretrain`, as `vla campaign run configs/campaign/pretrain.toml`
# with this script's choices as `--set` overrides (docs/guide/campaign.md):
#   datagen of the 20 pretraining tasks (the libero_spatial, libero_object and libero_goal tasks
#   outside LIBERO-Core, so every Core scene is in it; scripted experts, DART-recorded with
#   --seed 11 and --dart 0.25 like the Core data; --max-attempts 12 because the top-drawer bowl's
#   expert succeeds about half the time (43 rollouts for 20 demos), and 6 failures in a row would
#   give the task up) -> `train --config configs/pretrain.toml` (the Core recipe, from scratch)
#   -> a closed-loop evaluation of its last checkpoint on the pretraining tasks (EPISODES
#   official init states each, seed 0) -> `vla export` of that checkpoint with its evaluation
#   into OUT.
# The paper fine-tunes miniVLA pretrained on LIBERO-90; our paper configs train from scratch (the
# recipe that reached 78-83 % on LIBERO-Core), so this checkpoint is for fine-tuning experiments:
#   train --config configs/lt.toml --set train.init_from=models/pretrain --set train.out=runs/lt_ft
#
# Usage: scripts/experiments/pretrain.sh            # run (or continue) every step
#        DRY_RUN=1 scripts/experiments/pretrain.sh  # the plan, what is done, the estimate
# Environment -> campaign: STATE (campaign.state; default runs/headline-pretrain), COUNTS
# (datagen.pretrain.counts: demos per task, default 10: 200 demos), EPISODES
# (evaluation.pretrain.episodes: per task, default 10: 200 episodes), OUT (export.pretrain.out;
# default models/pretrain), NOTES (a markdown file for the export's README, e.g. how the run
# went) and FORCE=1 (replace an existing OUT; without it the export step fails and leaves OUT as
# it is) as export.pretrain.args, DRY_RUN=1 (--dry-run), VLA (default target/release/vla). Each
# step's wall time and machine go to $STATE/timings.jsonl.
set -euo pipefail
cd "$(dirname "$0")/../.."
VLA=${VLA:-target/release/vla}
SET=()
if [ -n "${STATE:-}" ]; then SET+=(--set "campaign.state=$STATE"); fi
if [ -n "${COUNTS:-}" ]; then SET+=(--set "datagen.pretrain.counts=\"$COUNTS\""); fi
if [ -n "${EPISODES:-}" ]; then SET+=(--set "evaluation.pretrain.episodes=$EPISODES"); fi
if [ -n "${OUT:-}" ]; then SET+=(--set "export.pretrain.out=$OUT"); fi
EXPORT_ARGS=()
if [ -n "${NOTES:-}" ]; then EXPORT_ARGS+=("\"--notes\"" "\"$NOTES\""); fi
if [ "${FORCE:-0}" = 1 ]; then EXPORT_ARGS+=("\"--force\""); fi
if [ ${#EXPORT_ARGS[@]} -gt 0 ]; then SET+=(--set "export.pretrain.args=[$(IFS=,; echo "${EXPORT_ARGS[*]}")]"); fi
DRY=()
if [ "${DRY_RUN:-0}" = 1 ]; then DRY=(--dry-run); fi
[ -x "$VLA" ] || { echo "$VLA not found: build with scripts/setup.sh (cargo build --release)" >&2; exit 1; }
export RUST_LOG=${RUST_LOG:-info}
exec "$VLA" campaign run configs/campaign/pretrain.toml ${SET[@]+"${SET[@]}"} ${DRY[@]+"${DRY[@]}"}
