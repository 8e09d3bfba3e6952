#!/usr/bin/env bash
# The paper's headline experiments end to end (Table 3, Fig. 1, Fig. 2, Fig. 4; §III, §V-A):
#   datagen (LIBERO-Core-FULL, DART-recorded), then for LT, APA and FULL in that order: training
#   with one recipe (the reference policy's, from scratch, 10 epochs each: configs/lt.toml) ->
#   checkpoint selection (vla select over the last 6 checkpoints, 4 sampled-layout episodes per
#   task) -> evaluation on every official init state once (50 episodes per task, seed 0, 350
#   steps); vla compare for APA vs LT and LT vs FULL; vla report.
# The paper's protocol is 30 episodes x seeds 0, 1, 2 per task; its seeds permute the same 50 init
# states, so 90 of its episodes cover at most 50 layouts. EPISODES=30 SEEDS=0,1,2 runs it as printed.
#
# Resumable step by step: a finished step leaves $STATE/done/<step>, and a rerun skips it. A step
# cut short by a stop is run again, and its command resumes: datagen, augment, select and eval
# continue their own output directories, and train gets --resume once the run has a `last`
# checkpoint. Delete $STATE/done/<step> to run a step again. Every attempt of a step appends
# one JSON line to $STATE/timings.jsonl ({"step", "status", "wall_s", "started", "finished"}),
# which `vla report --timings` turns into the compute table of docs/results.md.
#
#   scripts/experiments/headline.sh            # run (or continue) everything
#   DRY_RUN=1 scripts/experiments/headline.sh  # print each step and whether it would run or be skipped
#
# Environment: STATE (default runs/headline), VLA (default target/release/vla), DRY_RUN=1,
# EPISODES / SEEDS (the evaluation, default 50 / 0), TRAIN_SEEDS (more training seeds after
# seed 0's runs, e.g. "1"; default none).
# Takes days on a 2-core machine; never run two copies at once (or while a `vla datagen` on the
# same --out is running: the script's datagen step would write into the same directory).
set -euo pipefail
cd "$(dirname "$0")/../.."
STATE=${STATE:-runs/headline}
VLA=${VLA:-target/release/vla}
DRY_RUN=${DRY_RUN:-0}
LOG=$STATE/timings.jsonl
export RUST_LOG=${RUST_LOG:-info}

# The evaluation protocol (§III-C, §V): the same for every run.
PROTOCOL=(--tasks core --episodes "${EPISODES:-50}" --seeds "${SEEDS:-0}" --max-steps 350 --workers 2)

if [ "$DRY_RUN" != 1 ]; then
  [ -x "$VLA" ] || { echo "$VLA not found: build with scripts/setup.sh (cargo build --release)" >&2; exit 1; }
  mkdir -p "$STATE/done"
fi

marker() { echo "$STATE/done/${1//:/_}"; }

# step NAME CMD...: run CMD unless NAME is done; log its wall time either way it ends.
step() {
  local name=$1; shift
  local m; m=$(marker "$name")
  if [ -f "$m" ]; then
    echo "skip  $name (done $(cat "$m"))"
    return 0
  fi
  if [ "$DRY_RUN" = 1 ]; then
    echo "run   $name: $(describe "$@")"
    return 0
  fi
  echo "== $name: $(describe "$@")"
  local t0 started status=done
  t0=$(date +%s); started=$(date -u +%FT%TZ)
  "$@" || status=failed
  printf '{"step":"%s","status":"%s","wall_s":%d,"started":"%s","finished":"%s"}\n' \
    "$name" "$status" $(( $(date +%s) - t0 )) "$started" "$(date -u +%FT%TZ)" >> "$LOG"
  if [ "$status" != done ]; then
    echo "step $name failed; fix the cause and rerun $0 (finished steps are skipped)" >&2
    exit 1
  fi
  date -u +%FT%TZ > "$m"
}

# train_out CONFIG: its train.out.
train_out() { sed -n 's/^out *= *"\([^"]*\)".*/\1/p' "$1" | head -n1; }

# train_args CONFIG [SEED]: the train arguments of the config's run, or (with SEED) of that
# training seed's run: train.seed=SEED into <train.out>_s<SEED>; --resume once it has a `last`.
train_args() {
  local cfg=$1 seed=${2:-} out
  out=$(train_out "$cfg")
  [ -n "$out" ] || { echo "$cfg: no train.out" >&2; return 1; }
  local args=(train --config "$cfg")
  if [ -n "$seed" ]; then
    out=${out}_s$seed
    args+=(--set "train.seed=$seed" --set "train.out=$out")
  fi
  [ -f "$out/last" ] && args+=(--resume)
  echo "${args[@]}"
}

# train_run CONFIG [SEED]: a fresh run, or --resume when its train.out already has a checkpoint.
train_run() {
  local args
  args=$(train_args "$@") || return 1
  # shellcheck disable=SC2086 # the arguments hold no spaces (config paths and seeds)
  "$VLA" $args
}

# describe CMD...: the command as it will run (train_run resolved to fresh or --resume).
describe() {
  if [ "$1" = train_run ]; then
    shift
    echo "$VLA $(train_args "$@")"
  else
    echo "$*"
  fi
}

# select_eval RUN: pick the run's best of its last 6 checkpoints, then evaluate it.
select_eval() {
  step "select:$1"     "$VLA" select --run "runs/$1" --last 6 --episodes 4 --workers 2
  step "eval:$1"       "$VLA" eval --checkpoint "runs/$1/best" --out "runs/$1/eval" "${PROTOCOL[@]}"
}

# The cheapest finding first: LT and APA train in ~45 min each (9,520 / ~10,300 steps), FULL in
# ~2.5 h (28,000 steps), so APA vs LT (Fig. 4) is complete before the FULL run starts.
step datagen:full      "$VLA" datagen --tasks core --counts full --workers 2 --fast-render --seed 11 --dart 0.25 --out data/libero_core_full_dart
step train:lt          train_run configs/lt.toml
select_eval lt
step augment:apa       "$VLA" augment --config configs/apa.toml
step train:apa         train_run configs/apa.toml
select_eval apa
step compare:apa       "$VLA" compare --exposed runs/apa/eval --reference runs/lt/eval --out "$STATE/compare_apa_vs_lt"
step train:full        train_run configs/full.toml
select_eval full
step compare:lt        "$VLA" compare --exposed runs/lt/eval --reference runs/full/eval --out "$STATE/compare_lt_vs_full"

# More training seeds (TRAIN_SEEDS, e.g. "1 2"): the same three runs with train.seed = s into
# runs/<run>_s<s> (APA on the same augmented demos), each selected, evaluated and compared the
# same way, and reported as runs of their own (lt_s1, ...) beside seed 0's.
EXTRA=()
for s in ${TRAIN_SEEDS:-}; do
  step "train:lt_s$s"    train_run configs/lt.toml "$s"
  select_eval "lt_s$s"
  step "train:apa_s$s"   train_run configs/apa.toml "$s"
  select_eval "apa_s$s"
  step "compare:apa_s$s" "$VLA" compare --exposed "runs/apa_s$s/eval" --reference "runs/lt_s$s/eval" --out "$STATE/compare_apa_vs_lt_s$s"
  step "train:full_s$s"  train_run configs/full.toml "$s"
  select_eval "full_s$s"
  step "compare:lt_s$s"  "$VLA" compare --exposed "runs/lt_s$s/eval" --reference "runs/full_s$s/eval" --out "$STATE/compare_lt_vs_full_s$s"
  EXTRA+=(--run "lt_s$s=runs/lt_s$s/eval" --run "apa_s$s=runs/apa_s$s/eval" --run "full_s$s=runs/full_s$s/eval")
done

# The report reads every evaluation and the timings, so it runs every time (it takes seconds).
REPORT=("$VLA" report --run full=runs/full/eval --run lt=runs/lt/eval --run apa=runs/apa/eval "${EXTRA[@]}"
        --out docs/results --timings "$LOG" --fill docs/results.md)
if [ "$DRY_RUN" = 1 ]; then
  echo "run   report: ${REPORT[*]} (every time)"
else
  echo "== report: ${REPORT[*]}"
  "${REPORT[@]}"
fi
