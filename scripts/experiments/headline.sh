#!/usr/bin/env bash
# The paper's headline experiments end to end (Table 3, Fig. 1, Fig. 2, Fig. 4; §III, §V-A), as
# `vla campaign run` of a campaign file with this script's choices as `--set` overrides
# (docs/guide/campaign.md): datagen (LIBERO-Core-FULL, DART-recorded), then for LT, APA and FULL
# in that order: training with one recipe (the reference policy's, from scratch, 10 epochs each:
# configs/lt.toml) -> checkpoint selection (vla select over the last 6 checkpoints, 4
# sampled-layout episodes per task) -> evaluation on every official init state once (50 episodes
# per task, seed 0, 350 steps); vla compare for APA vs LT and LT vs FULL; vla report.
# The paper's protocol is 30 episodes x seeds 0, 1, 2 per task; its seeds permute the same 50 init
# states, so 90 of its episodes cover at most 50 layouts. EPISODES=30 SEEDS=0,1,2 runs it as printed.
#
# Resumable: a step whose output is complete is skipped, and a step cut short continues its own
# output (train gets --resume once the run has a `last` checkpoint). Every attempt of a step
# appends one JSON line to $STATE/timings.jsonl ({"step", "status", "wall_s", "started",
# "finished", "machine"}), which `vla report --timings` turns into the compute table.
#
#   scripts/experiments/headline.sh            # run (or continue) everything
#   DRY_RUN=1 scripts/experiments/headline.sh  # the plan: each step, done or to run, and the estimate
#
# Environment -> campaign:
#   DATA=full (default)      configs/campaign/headline.toml
#   DATA=lt                  configs/campaign/ltdata.toml: LT and APA only, on the LT-count
#                            datagen, FULL the shipped reference's evaluation (FULL_REF)
#   DATA=lt FULL_RUN=1       configs/campaign/ltdata_full.toml: FULL on the same draw after them,
#                            compared with FULL_REF as `compare:full_ref`
#   STATE                    campaign.state (default the file's: runs/headline, runs/headline-ltdata)
#   EPISODES, SEEDS          evaluation.core.episodes, evaluation.core.seeds (default 50, 0)
#   TRAIN_SEEDS="1 2"        campaign.seeds = [0, 1, 2]: more training seeds after seed 0's runs,
#                            reported as training seeds of their condition
#   FULL_REF                 the FULL reference's eval.json for DATA=lt (default
#                            models/core-full/eval.json; it must exist)
#   FROM_RECORDS=DIR         condition.<run>.from_records = DIR for each of lt, apa (and full
#                            with DATA=full or FULL_RUN=1) that has DIR/<run>/eval.json: on a
#                            machine whose runs/ are gone, the committed evaluation stands for the
#                            run (copied into its eval directory, never over one there; its steps
#                            count as done, and so do the datagen and augment when no run left
#                            needs them; its timings lines start a new log). E.g.
#                            DATA=lt FULL_RUN=1 FROM_RECORDS=docs/results/ltdata adds FULL to the
#                            committed LT and APA.
#   DRY_RUN=1                --dry-run
#   VLA                      the vla binary (default target/release/vla)
# Takes days on a 2-core machine; never run two copies at once.
set -euo pipefail
cd "$(dirname "$0")/../.."
VLA=${VLA:-target/release/vla}
DATA=${DATA:-full}
case $DATA/${FULL_RUN:-0} in
  full/*) FILE=configs/campaign/headline.toml; RUNS=(lt apa full) ;;
  lt/1)   FILE=configs/campaign/ltdata_full.toml; RUNS=(lt apa full); REF_COMPARE=full_ref ;;
  lt/*)   FILE=configs/campaign/ltdata.toml; RUNS=(lt apa); REF_COMPARE=lt ;;
  *) echo "DATA=$DATA: expected full or lt" >&2; exit 2 ;;
esac
SET=()
if [ -n "${STATE:-}" ]; then SET+=(--set "campaign.state=$STATE"); fi
if [ -n "${EPISODES:-}" ]; then SET+=(--set "evaluation.core.episodes=$EPISODES"); fi
if [ -n "${SEEDS:-}" ]; then SET+=(--set "evaluation.core.seeds=\"$SEEDS\""); fi
seeds=0
for s in ${TRAIN_SEEDS:-}; do seeds+=", $s"; done
if [ "$seeds" != 0 ]; then SET+=(--set "campaign.seeds=[$seeds]"); fi
if [ "$DATA" = lt ]; then
  FULL_REF=${FULL_REF:-models/core-full/eval.json}
  [ -f "$FULL_REF" ] || { echo "FULL_REF=$FULL_REF: no such file (DATA=lt compares with the FULL reference's evaluation)" >&2; exit 2; }
  name=full
  if [ "${FULL_RUN:-0}" = 1 ]; then name=full_ref; fi
  SET+=(--set "compare.$REF_COMPARE.reference=$FULL_REF" --set "report.extra=[\"$name=$FULL_REF\"]")
fi
if [ -n "${FROM_RECORDS:-}" ]; then
  [ -d "$FROM_RECORDS" ] || { echo "FROM_RECORDS=$FROM_RECORDS: no such directory" >&2; exit 2; }
  for r in "${RUNS[@]}"; do
    if [ -f "$FROM_RECORDS/$r/eval.json" ]; then SET+=(--set "condition.$r.from_records=$FROM_RECORDS"); fi
  done
fi
DRY=()
if [ "${DRY_RUN:-0}" = 1 ]; then DRY=(--dry-run); fi
[ -x "$VLA" ] || { echo "$VLA not found: build with scripts/setup.sh (cargo build --release)" >&2; exit 1; }
export RUST_LOG=${RUST_LOG:-info}
exec "$VLA" campaign run "$FILE" ${SET[@]+"${SET[@]}"} ${DRY[@]+"${DRY[@]}"}
