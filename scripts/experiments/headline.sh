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
# one JSON line to $STATE/timings.jsonl ({"step", "status", "wall_s", "started", "finished",
# "machine"}), which `vla report --timings` turns into the compute table of docs/results.md.
#
#   scripts/experiments/headline.sh            # run (or continue) everything
#   DRY_RUN=1 scripts/experiments/headline.sh  # print each step and whether it would run or be skipped
#
# configs/campaign/headline.toml is this script's default run (DATA=full) as a campaign file:
# `vla campaign run configs/campaign/headline.toml` runs the same steps with the same commands,
# step names and timings log, and can run them on a Ray cluster (docs/guide/campaign.md).
#
# Environment: STATE (default runs/headline), VLA (default target/release/vla), DRY_RUN=1,
# EPISODES / SEEDS (the evaluation, default 50 / 0), TRAIN_SEEDS (more training seeds after
# seed 0's runs, e.g. "1"; default none), DATA (full, the default, or lt; below).
#
# DATA=lt: LT and APA only (Fig. 4), for a machine whose disk may not outlive a ~3 h sitting.
# The datagen makes only the LT counts (154 demos, 31 min with 2 workers against ~1.5 h for FULL's 435)
# into data/libero_core_lt_dart: a task's demos are its first k slots, the same demos a FULL
# datagen with the same --seed makes first (each slot's layout and noise are drawn from the seed,
# the task and the slot alone), so the LT set is a seeded subset of FULL's demos, though not the
# one data.subset_seed draws from a FULL directory. LT and APA train on it with --set overrides
# (data.root, data.augmented, train.out) into runs/ltdata/{lt,apa}; STATE defaults to
# runs/headline-ltdata; no FULL run. FULL is the shipped reference policy's evaluation instead,
# FULL_REF (default models/core-full/eval.json, trained on an older FULL datagen of the same
# recipe): when it exists, compare:lt compares LT against it and the report shows it as `full`.
# The report goes to docs/results/ltdata (docs/results.md is left to the FULL/LT/APA report).
# DATA=lt FULL_RUN=1: after LT and APA, FULL on the same draw: the FULL datagen grows the LT task
# files into data/libero_core_full_dart (281 more demos), configs/full.toml trains on it into
# runs/ltdata/full, which is selected and evaluated and stands for FULL in compare:lt and the
# report (so the three runs share one datagen: the LT demos are each task's first slots of the
# FULL ones); with FULL_REF present, compare:full_ref compares this FULL run against it (two
# FULL trainings on different draws) and the report adds it as `full_ref`.
# Records: after the report, each evaluated run's eval.json, eval.md, eval_config.json,
# success.png, selection.md and episodes.jsonl (gzipped) go to <report dir>/<run>/ (docs/results, or docs/results/ltdata for
# DATA=lt), every comparison's compare.md to <report dir>/compare_<a>_vs_<b>.md and the timings log
# to <report dir>/timings.jsonl: the files to commit, since runs/ may not outlive the sitting.
# FROM_RECORDS=DIR (e.g. docs/results/ltdata): on a machine whose runs/ are gone, the
# evaluations kept in DIR/<run>/eval.json (lt, apa, and full for DATA=full or FULL_RUN=1) stand
# for those runs: each is copied into $RUNS/<run>/eval (never over an evaluation already there),
# its train/select/eval steps (augment:apa with APA, datagen:full with a DATA=lt FULL run) are
# marked done, and their lines of DIR/timings.jsonl start a new timings log. With every run
# restored the datagen is not needed either; with TRAIN_SEEDS it is (and so is APA's augment),
# since the other seeds' runs train on its demos. The comparisons and the report run from the
# restored evaluations. Used with DATA=lt FULL_RUN=1 to add FULL to committed LT/APA.
# Takes days on a 2-core machine; never run two copies at once (or while a `vla datagen` on the
# same --out is running: the script's datagen step would write into the same directory).
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=${DATA:-full}
full_root=data/libero_core_full_dart lt_root=data/libero_core_lt_dart
case $DATA in
  full) STATE=${STATE:-runs/headline}; RUNS=runs; DATA_ROOT=$full_root; REC_DIR=docs/results
        DATA_SET=(); AUG_SET=(); REPORT_OUT=(--out "$REC_DIR" --fill docs/results.md) ;;
  lt)   STATE=${STATE:-runs/headline-ltdata}; RUNS=runs/ltdata; REC_DIR=docs/results/ltdata
        DATA_ROOT=$lt_root; DATA_SET=(--set "data.root=$lt_root")
        AUG_SET=(--set data.augmented=data/apa_core_ltdata_dart)
        REPORT_OUT=(--out "$REC_DIR"); FULL_REF=${FULL_REF:-models/core-full/eval.json} ;;
  *) echo "DATA=$DATA: expected full or lt" >&2; exit 2 ;;
esac
# The step machinery (marker, step, timings with the machine, train_run): shared with pretrain.sh.
source scripts/experiments/steps.sh

# The evaluation protocol (§III-C, §V): the same for every run.
PROTOCOL=(--tasks core --episodes "${EPISODES:-50}" --seeds "${SEEDS:-0}" --max-steps 350 --workers 2)

# select_eval RUN: pick the run's best of its last 6 checkpoints, then evaluate it.
select_eval() {
  step "select:$1"     "$VLA" select --run "$RUNS/$1" --last 6 --episodes 4 --workers 2
  step "eval:$1"       "$VLA" eval --checkpoint "$RUNS/$1/best" --out "$RUNS/$1/eval" "${PROTOCOL[@]}"
}

# experiment [SEED]: LT, APA and FULL with training seed 0 (no SEED: runs/lt, ...) or SEED
# (runs/lt_s<SEED>, ...), each trained, selected and evaluated, with both comparisons. The
# cheapest finding first: LT and APA train in ~45 min each (9,520 / ~10,300 steps), FULL in
# ~2.5 h (28,000 steps), so APA vs LT (Fig. 4) is complete before the FULL run starts. The APA
# demos are augmented once, before seed 0's APA run; every seed trains on the same ones.
experiment() {
  local seed=${1:-} x=${1:+_s$1}
  step "train:lt$x"      train_run configs/lt.toml "$seed" ${DATA_SET[@]+"${DATA_SET[@]}"}
  select_eval "lt$x"
  if [ -z "$seed" ]; then
    step augment:apa     "$VLA" augment --config configs/apa.toml ${DATA_SET[@]+"${DATA_SET[@]}"} ${AUG_SET[@]+"${AUG_SET[@]}"}
  fi
  step "train:apa$x"     train_run configs/apa.toml "$seed" ${DATA_SET[@]+"${DATA_SET[@]}"} ${AUG_SET[@]+"${AUG_SET[@]}"}
  select_eval "apa$x"
  step "compare:apa$x"   "$VLA" compare --exposed "$RUNS/apa$x/eval" --reference "$RUNS/lt$x/eval" --out "$STATE/compare_apa_vs_lt$x"
  if [ "$DATA" = full ]; then
    step "train:full$x"  train_run configs/full.toml "$seed"
    select_eval "full$x"
    step "compare:lt$x"  "$VLA" compare --exposed "runs/lt$x/eval" --reference "runs/full$x/eval" --out "$STATE/compare_lt_vs_full$x"
    REPORT_RUNS+=(--run "full$x=runs/full$x/eval")
  elif [ "${FULL_RUN:-0}" = 1 ]; then
    if [ -z "$seed" ]; then datagen_step full "$full_root"; fi
    step "train:full$x"  train_run configs/full.toml "$seed"
    select_eval "full$x"
    step "compare:lt$x"  "$VLA" compare --exposed "$RUNS/lt$x/eval" --reference "$RUNS/full$x/eval" --out "$STATE/compare_lt_vs_full$x"
    REPORT_RUNS+=(--run "full$x=$RUNS/full$x/eval")
    # Two FULL trainings on different draws: the run-to-run spread the one-seed verdicts leave out.
    if [ -z "$seed" ] && [ -f "${FULL_REF:-}" ]; then
      step compare:full_ref "$VLA" compare --exposed "$RUNS/full/eval" --reference "$FULL_REF" --out "$STATE/compare_full_vs_ref"
      REPORT_RUNS+=(--run "full_ref=$FULL_REF")
    fi
  elif [ -f "${FULL_REF:-}" ]; then
    step "compare:lt$x"  "$VLA" compare --exposed "$RUNS/lt$x/eval" --reference "$FULL_REF" --out "$STATE/compare_lt_vs_full$x"
  fi
  REPORT_RUNS+=(--run "lt$x=$RUNS/lt$x/eval" --run "apa$x=$RUNS/apa$x/eval")
}

# restore_from_records: FROM_RECORDS (above).
restore_from_records() {
  [ -n "${FROM_RECORDS:-}" ] || return 0
  [ -d "$FROM_RECORDS" ] || { echo "FROM_RECORDS=$FROM_RECORDS: no such directory" >&2; exit 2; }
  local r st steps restored=" " fresh_log=0 runs=(lt apa) data_steps=1
  [ -e "$LOG" ] || fresh_log=1
  if [ "$DATA" = full ] || [ "${FULL_RUN:-0}" = 1 ]; then runs+=(full); fi
  # TRAIN_SEEDS' runs train on the datagen's demos and APA's grafts: those steps then run.
  local seeds=${TRAIN_SEEDS:-}
  if [ -n "${seeds// /}" ]; then data_steps=0; fi
  # ... also when an earlier call without TRAIN_SEEDS marked them restored.
  for st in datagen:lt datagen:full augment:apa; do
    if [ "$data_steps" = 0 ] && [ "$DRY_RUN" != 1 ] && grep -qs '^restored from' "$(marker "$st")"; then
      rm "$(marker "$st")" && echo "unmark $st (restored, but TRAIN_SEEDS' runs need what it makes)"
    fi
  done
  for r in "${runs[@]}"; do
    [ -f "$FROM_RECORDS/$r/eval.json" ] || continue
    if [ -e "$RUNS/$r/eval" ]; then echo "keep  $RUNS/$r/eval (not restored from $FROM_RECORDS)"; continue; fi
    steps="train:$r select:$r eval:$r"
    if [ "$data_steps" = 1 ] && [ "$r" = apa ]; then steps="augment:apa $steps"; fi
    if [ "$data_steps" = 1 ] && [ "$r" = full ] && [ "$DATA" = lt ]; then steps="datagen:full $steps"; fi
    echo "restore $r from $FROM_RECORDS/$r/eval.json: $steps"
    restored+="$r "
    [ "$DRY_RUN" = 1 ] && continue
    mkdir -p "$RUNS/$r/eval.tmp" && cp "$FROM_RECORDS/$r/eval.json" "$RUNS/$r/eval.tmp/" && mv "$RUNS/$r/eval.tmp" "$RUNS/$r/eval"
    for st in $steps; do restore_step "$st" "$fresh_log"; done
  done
  [ "$DRY_RUN" = 1 ] || [ "$data_steps" = 0 ] && return 0
  # The datagen only when no run left to make needs its demos (APA's augment grafts LT's).
  case "$DATA$restored" in
    "lt lt apa "*) restore_step datagen:lt "$fresh_log" ;;
    "full lt apa full ") restore_step datagen:full "$fresh_log" ;;
  esac
}

# restore_step NAME FRESH_LOG: NAME's marker, and (into a log this run started) its recorded lines.
restore_step() {
  echo "restored from $FROM_RECORDS" > "$(marker "$1")"
  if [ "$2" = 1 ] && [ -f "$FROM_RECORDS/timings.jsonl" ]; then
    grep -F "\"step\":\"$1\"," "$FROM_RECORDS/timings.jsonl" >> "$LOG" || true
  fi
}
restore_from_records

# A FULL datagen into a new directory starts from the LT-count datagen's task files when there
# are any (DATA=lt's): `vla datagen` grows each to its FULL count and makes only the missing demos
# (281 of 435), after checking that every stored demo is its slot's under this --seed.
grow_full_from_lt() {
  if [ "$DRY_RUN" != 1 ] && [ ! -e "$full_root" ] && compgen -G "$lt_root/*_demo.hdf5" > /dev/null; then
    rm -rf "$full_root.tmp" && mkdir -p "$full_root.tmp" && cp "$lt_root"/*_demo.hdf5 "$full_root.tmp/"
    mv "$full_root.tmp" "$full_root"
    echo "datagen:full starts from the task files of $lt_root (copied into $full_root)"
  fi
}

# datagen_step COUNTS OUT: the Core datagen of one count set (a FULL one grows the LT files first).
datagen_step() {
  if [ "$1" = full ]; then grow_full_from_lt; fi
  step "datagen:$1"    "$VLA" datagen --tasks core --counts "$1" --out "$2" --workers 2 --fast-render --seed 11 --dart 0.25
}
datagen_step "$DATA" "$DATA_ROOT"
REPORT_RUNS=()
if [ "$DATA" = lt ] && [ "${FULL_RUN:-0}" != 1 ] && [ -f "$FULL_REF" ]; then REPORT_RUNS+=(--run "full=$FULL_REF"); fi
experiment
# More training seeds (TRAIN_SEEDS, e.g. "1 2"), after seed 0's: reported as runs of their own
# (full_s1, lt_s1, apa_s1, ...) beside seed 0's.
for s in ${TRAIN_SEEDS:-}; do experiment "$s"; done

# put SRC DEST: copy through a temporary name, so DEST is never left half-written.
put() { cp "$1" "$2.tmp" && mv "$2.tmp" "$2"; }

# save_records: the records above (Records), from the files that exist: a restored run has only
# its eval.json, so its richer committed records are kept. Shipped references (FULL_REF) are not
# this script's runs and are left where they are.
save_records() {
  local a name path f
  for a in "${REPORT_RUNS[@]}"; do
    name=${a%%=*} path=${a#*=}
    if [ "$a" = --run ] || [ "${path#"$RUNS"/}" = "$path" ] || [ ! -f "$path/eval.json" ]; then continue; fi
    mkdir -p "$REC_DIR/$name"
    for f in "$path"/{eval.json,eval.md,eval_config.json,success.png} "${path%/eval}/selection.md"; do
      if [ -f "$f" ]; then put "$f" "$REC_DIR/$name/${f##*/}"; fi
    done
    # Every episode, so a per-episode claim can be checked later (tests/results_records.rs).
    if [ -f "$path/episodes.jsonl" ]; then
      gzip -9 -n -c "$path/episodes.jsonl" >"$REC_DIR/$name/episodes.jsonl.gz.tmp"
      mv "$REC_DIR/$name/episodes.jsonl.gz.tmp" "$REC_DIR/$name/episodes.jsonl.gz"
    fi
  done
  for f in "$STATE"/compare_*/compare.md; do
    if [ -f "$f" ]; then a=${f%/compare.md}; put "$f" "$REC_DIR/${a##*/}.md"; fi
  done
  if [ -f "$LOG" ]; then put "$LOG" "$REC_DIR/timings.jsonl"; fi
}

# The report reads every evaluation and the timings, so it runs every time (it takes seconds).
REPORT=("$VLA" report "${REPORT_RUNS[@]}" --timings "$LOG" "${REPORT_OUT[@]}")
if [ "$DRY_RUN" = 1 ]; then
  echo "run   report: ${REPORT[*]} (every time)"
  echo "run   records: into $REC_DIR (every time)"
else
  echo "== report: ${REPORT[*]}"
  "${REPORT[@]}"
  save_records
  echo "== records: into $REC_DIR"
fi
