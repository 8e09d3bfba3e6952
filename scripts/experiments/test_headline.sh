#!/usr/bin/env bash
# Tests headline.sh's step logic in a second, without the simulator or training: a fake `vla`
# records its arguments and fails once on a chosen step. Checks that a failed step stops the
# script and logs a `failed` line, that a rerun skips the finished steps and continues at the
# failed one, that every attempt has a timings line, that DRY_RUN=1 runs nothing, that
# train gets --resume once its run has a `last` pointer, and that TRAIN_SEEDS adds the runs of
# more training seeds, that DATA=lt runs LT and APA on the LT-only data into their own
# runs, without FULL (against the shipped FULL evaluation when there is one), and that a FULL
# datagen starts from the LT datagen's files, and that DATA=lt FULL_RUN=1 adds FULL on the same
# draw after them, and that FROM_RECORDS restores committed LT/APA evaluations in place of their runs,
# and that a stop (SIGTERM) during a step still logs that attempt's time, and that every
# timings line names its machine.
source "$(dirname "$0")/test_steps_lib.sh"

# 1. The select of FULL fails: everything before it (LT and APA trained, selected, evaluated and
#    compared; FULL trained) is done, nothing after it ran.
if FAKE_FAIL="select --run runs/full" "$here/headline.sh" > "$tmp/out1" 2>&1; then fail "a failing step must stop the script"; fi
grep -q 'select --run runs/full' "$tmp/calls" || fail "select was not called"
grep -q 'eval --checkpoint runs/full/best' "$tmp/calls" && fail "eval ran after the failed select"
[ -f "$STATE/done/train_apa" ] || fail "train:apa has no marker"
[ -f "$STATE/done/compare_apa" ] || fail "compare:apa (before FULL) has no marker"
grep -q 'compare --exposed runs/lt/eval' "$tmp/calls" && fail "compare:lt ran before FULL was evaluated"
[ -f "$STATE/done/select_full" ] && fail "the failed step has a marker"
grep -q '"step":"select:full","status":"failed"' "$STATE/timings.jsonl" || fail "no failed line in the log"
[ "$(wc -l < "$STATE/timings.jsonl")" -eq 11 ] || fail "expected 11 log lines, got $(wc -l < "$STATE/timings.jsonl")"

# 2. DRY_RUN=1 runs nothing and reports the skips.
: > "$tmp/calls"
DRY_RUN=1 "$here/headline.sh" > "$tmp/out2"
[ -s "$tmp/calls" ] && fail "DRY_RUN called vla"
grep -q '^skip  train:apa (done ' "$tmp/out2" || fail "DRY_RUN does not show train:apa as skipped"
grep -q '^run   select:full: ' "$tmp/out2" || fail "DRY_RUN does not show select:full to run"
[ "$(grep -c '^skip' "$tmp/out2")" -eq 10 ] || fail "DRY_RUN: expected 10 skipped steps"

# 3. The rerun continues at select:full and finishes; the report runs at the end.
: > "$tmp/calls"
"$here/headline.sh" > "$tmp/out3" 2>&1 || { cat "$tmp/out3"; fail "the rerun failed"; }
head -n1 "$tmp/calls" | grep -q '^select --run runs/full' || fail "the rerun did not start at select:full: $(head -n1 "$tmp/calls")"
grep -q '^datagen\|^train' "$tmp/calls" && fail "the rerun repeated finished steps"
tail -n1 "$tmp/calls" | grep -q '^report --run full=runs/full/eval --run lt=runs/lt/eval --run apa=runs/apa/eval' || fail "no report at the end"
[ "$(grep -c '"step":"select:full"' "$STATE/timings.jsonl")" -eq 2 ] || fail "select:full should have two attempts logged"
python3 -c "import json,sys; [json.loads(l) for l in open(sys.argv[1])]" "$STATE/timings.jsonl" || fail "the log is not JSON lines"
# Every line names the machine it ran on (CPU model, count, SIMD level), the same on every line.
python3 -c "
import json, sys
ms = {json.loads(l).get('machine') for l in open(sys.argv[1])}
assert len(ms) == 1 and None not in ms and ' CPUs, ' in ms.pop(), ms
" "$STATE/timings.jsonl" || fail "the log lines do not all name the machine: $(head -n1 "$STATE/timings.jsonl")"

# 4. train gets --resume once the run has a `last` pointer, both in DRY_RUN and for real.
rm "$STATE/done/train_lt"
DRY_RUN=1 "$here/headline.sh" > "$tmp/out5"
grep -q '^run   train:lt: .*train --config configs/lt.toml$' "$tmp/out5" || fail "train:lt should start fresh"
mkdir -p "$tmp/repo/runs/lt" && echo ckpt-00000001 > "$tmp/repo/runs/lt/last"
DRY_RUN=1 "$here/headline.sh" > "$tmp/out6"
grep -q '^run   train:lt: .*train --config configs/lt.toml --resume$' "$tmp/out6" || fail "train:lt should resume"
: > "$tmp/calls"
"$here/headline.sh" > "$tmp/out4" 2>&1 || fail "the third run failed"
[ "$(head -n1 "$tmp/calls")" = "train --config configs/lt.toml --resume" ] || fail "train:lt did not resume: $(head -n1 "$tmp/calls")"
[ "$(wc -l < "$tmp/calls")" -eq 2 ] || fail "only train:lt and the report should have run: $(cat "$tmp/calls")"
# 5. TRAIN_SEEDS=1 adds seed 1's runs after seed 0's (which are done), into runs/<run>_s1, and
#    reports them; a rerun resumes the seed's training once it has a `last` pointer.
: > "$tmp/calls"
TRAIN_SEEDS=1 "$here/headline.sh" > "$tmp/out7" 2>&1 || { cat "$tmp/out7"; fail "the TRAIN_SEEDS run failed"; }
[ "$(head -n1 "$tmp/calls")" = "train --config configs/lt.toml --set train.seed=1 --set train.out=runs/lt_s1" ] \
  || fail "seed 1 should start with LT: $(head -n1 "$tmp/calls")"
grep -q '^train --config configs/apa.toml --set train.seed=1 --set train.out=runs/apa_s1$' "$tmp/calls" || fail "no APA seed-1 run"
grep -q '^compare --exposed runs/apa_s1/eval --reference runs/lt_s1/eval' "$tmp/calls" || fail "no APA vs LT compare for seed 1"
grep -q '^eval --checkpoint runs/full_s1/best --out runs/full_s1/eval' "$tmp/calls" || fail "no FULL seed-1 eval"
grep -q '^train --config configs/lt.toml$\|^datagen' "$tmp/calls" && fail "seed 0's steps ran again"
tail -n1 "$tmp/calls" | grep -q -- '--run apa=runs/apa/eval --run full_s1=runs/full_s1/eval --run lt_s1=runs/lt_s1/eval --run apa_s1=runs/apa_s1/eval --timings' \
  || fail "the report does not include seed 1's runs: $(tail -n1 "$tmp/calls")"
rm "$STATE/done/train_lt_s1"
mkdir -p "$tmp/repo/runs/lt_s1" && echo ckpt-00000001 > "$tmp/repo/runs/lt_s1/last"
DRY_RUN=1 TRAIN_SEEDS=1 "$here/headline.sh" > "$tmp/out8"
grep -q '^run   train:lt_s1: .*--set train.out=runs/lt_s1 --resume$' "$tmp/out8" || fail "train:lt_s1 should resume"
# 6. DATA=lt: the LT-count datagen, LT and APA with the data overrides into runs/ltdata/, no
#    FULL step, its own state directory, and the report outside docs/results.md.
: > "$tmp/calls"
STATE=$tmp/state-lt DATA=lt "$here/headline.sh" > "$tmp/out9" 2>&1 || { cat "$tmp/out9"; fail "the DATA=lt run failed"; }
head -n1 "$tmp/calls" | grep -q '^datagen --tasks core --counts lt --out data/libero_core_lt_dart ' || fail "DATA=lt datagen: $(head -n1 "$tmp/calls")"
grep -q '^train --config configs/lt.toml --set data.root=data/libero_core_lt_dart --set train.out=runs/ltdata/lt$' "$tmp/calls" || fail "DATA=lt: no LT run on the LT data"
grep -q '^augment --config configs/apa.toml --set data.root=data/libero_core_lt_dart --set data.augmented=data/apa_core_ltdata_dart$' "$tmp/calls" || fail "DATA=lt: augment"
grep -q '^train --config configs/apa.toml --set data.root=data/libero_core_lt_dart --set data.augmented=data/apa_core_ltdata_dart --set train.out=runs/ltdata/apa$' "$tmp/calls" || fail "DATA=lt: APA run"
grep -q '^compare --exposed runs/ltdata/apa/eval --reference runs/ltdata/lt/eval' "$tmp/calls" || fail "DATA=lt: compare:apa"
grep -q 'full' "$tmp/calls" && fail "DATA=lt ran a FULL step: $(grep full "$tmp/calls")"
tail -n1 "$tmp/calls" | grep -q -- '^report --run lt=runs/ltdata/lt/eval --run apa=runs/ltdata/apa/eval --timings .* --out docs/results/ltdata$' || fail "DATA=lt report: $(tail -n1 "$tmp/calls")"
[ "$(wc -l < "$tmp/state-lt/timings.jsonl")" -eq 9 ] || fail "DATA=lt: expected 9 steps"
# 7. DATA=lt with the shipped FULL reference's evaluation (FULL_REF, default
#    models/core-full/eval.json): LT is compared against it and the report shows it as `full`;
#    still no FULL training.
mkdir -p "$tmp/repo/models/core-full" && echo '{}' > "$tmp/repo/models/core-full/eval.json"
: > "$tmp/calls"
STATE=$tmp/state-lt2 DATA=lt "$here/headline.sh" > "$tmp/out10" 2>&1 || { cat "$tmp/out10"; fail "DATA=lt with FULL_REF failed"; }
grep -q '^compare --exposed runs/ltdata/lt/eval --reference models/core-full/eval.json --out .*/compare_lt_vs_full$' "$tmp/calls" \
  || fail "DATA=lt: no LT vs FULL_REF compare: $(grep compare "$tmp/calls")"
grep -q 'full.toml' "$tmp/calls" && fail "DATA=lt trained FULL"
tail -n1 "$tmp/calls" | grep -q -- '^report --run full=models/core-full/eval.json --run lt=runs/ltdata/lt/eval --run apa=runs/ltdata/apa/eval ' \
  || fail "DATA=lt report without FULL_REF: $(tail -n1 "$tmp/calls")"
[ "$(wc -l < "$tmp/state-lt2/timings.jsonl")" -eq 10 ] || fail "DATA=lt with FULL_REF: expected 10 steps"
: > "$tmp/calls"
STATE=$tmp/state-lt3 DATA=lt FULL_REF=elsewhere/none.json "$here/headline.sh" > "$tmp/out11" 2>&1 || fail "DATA=lt with a missing FULL_REF failed"
grep -q 'core-full\|compare_lt_vs_full' "$tmp/calls" && fail "a missing FULL_REF was used"
# 8. A FULL datagen into a new directory starts from the LT datagen's task files; an existing
#    FULL directory is left as it is.
mkdir -p "$tmp/repo/data/libero_core_lt_dart" && echo a > "$tmp/repo/data/libero_core_lt_dart/a_demo.hdf5"
STATE=$tmp/state-full2 "$here/headline.sh" > "$tmp/out12" 2>&1 || { cat "$tmp/out12"; fail "DATA=full with LT data failed"; }
[ "$(cat "$tmp/repo/data/libero_core_full_dart/a_demo.hdf5" 2>/dev/null)" = a ] || fail "the LT task files were not copied"
[ -f "$tmp/repo/data/libero_core_lt_dart/a_demo.hdf5" ] || fail "the LT task files were moved"
echo b > "$tmp/repo/data/libero_core_lt_dart/b_demo.hdf5"
STATE=$tmp/state-full3 "$here/headline.sh" > "$tmp/out13" 2>&1 || fail "the second DATA=full run failed"
[ -e "$tmp/repo/data/libero_core_full_dart/b_demo.hdf5" ] && fail "an existing FULL directory was changed"
# 9. DATA=lt FULL_RUN=1: after LT and APA, the FULL datagen grows the LT files (already copied
#    above, so the directory is left as it is), FULL trains on its own root into runs/ltdata/full,
#    and LT is compared against that run, which the report shows as `full`; the shipped FULL
#    reference is compared against it (compare:full_ref) and reported as `full_ref`.
: > "$tmp/calls"
STATE=$tmp/state-lt4 DATA=lt FULL_RUN=1 "$here/headline.sh" > "$tmp/out14" 2>&1 || { cat "$tmp/out14"; fail "DATA=lt FULL_RUN=1 failed"; }
grep -n . "$tmp/calls" | grep -q '^[0-9]*:datagen --tasks core --counts full --out data/libero_core_full_dart ' || fail "FULL_RUN: no FULL datagen"
[ "$(grep -n 'counts full' "$tmp/calls" | cut -d: -f1)" -gt "$(grep -n 'compare --exposed runs/ltdata/apa/eval' "$tmp/calls" | cut -d: -f1)" ] \
  || fail "FULL_RUN: the FULL datagen ran before APA was compared"
grep -q '^train --config configs/full.toml --set train.out=runs/ltdata/full$' "$tmp/calls" || fail "FULL_RUN: train:full: $(grep full.toml "$tmp/calls")"
grep -q '^eval --checkpoint runs/ltdata/full/best --out runs/ltdata/full/eval ' "$tmp/calls" || fail "FULL_RUN: eval:full"
grep -q '^compare --exposed runs/ltdata/lt/eval --reference runs/ltdata/full/eval --out ' "$tmp/calls" || fail "FULL_RUN: compare:lt"
grep -q -- '--exposed runs/ltdata/lt/eval --reference models/core-full' "$tmp/calls" && fail "FULL_RUN compared LT with the shipped FULL reference"
grep -q '^compare --exposed runs/ltdata/full/eval --reference models/core-full/eval.json --out ' "$tmp/calls" || fail "FULL_RUN: compare:full_ref"
tail -n1 "$tmp/calls" | grep -q -- '^report --run full=runs/ltdata/full/eval --run full_ref=models/core-full/eval.json --run lt=runs/ltdata/lt/eval --run apa=runs/ltdata/apa/eval ' \
  || fail "FULL_RUN report: $(tail -n1 "$tmp/calls")"
[ "$(wc -l < "$tmp/state-lt4/timings.jsonl")" -eq 15 ] || fail "FULL_RUN: expected 15 steps, got $(wc -l < "$tmp/state-lt4/timings.jsonl")"
#    The records: every evaluated run's files, the comparisons and the log, in the report's
#    directory; the shipped reference is not copied.
recs=$tmp/repo/docs/results/ltdata
for f in lt/eval.json apa/eval.json full/eval.json compare_lt_vs_full.md compare_full_vs_ref.md compare_apa_vs_lt.md; do
  [ -f "$recs/$f" ] || fail "FULL_RUN records: no $f in docs/results/ltdata: $(ls -R "$recs")"
done
cmp -s "$recs/timings.jsonl" "$tmp/state-lt4/timings.jsonl" || fail "FULL_RUN records: timings.jsonl is not the run's log"
[ -e "$recs/full_ref" ] && fail "FULL_RUN records: the shipped reference was copied"
ls -a "$recs" "$recs/full" | grep -q '\.tmp$' && fail "FULL_RUN records: a temporary file was left"
# 10. FROM_RECORDS: on a bare machine, committed LT and APA evaluations stand for their runs: no
#    LT datagen, training, selection or evaluation of them; the comparisons and the report read
#    the restored files; the timings log starts with the records' lines of the restored steps.
rec=$tmp/repo/records && mkdir -p "$rec/lt" "$rec/apa" && echo '{"lt":1}' > "$rec/lt/eval.json" && echo '{"apa":1}' > "$rec/apa/eval.json"
for st in datagen:lt train:lt select:lt eval:lt compare:lt augment:apa train:apa; do
  printf '{"step":"%s","status":"done","wall_s":60,"started":"a","finished":"b"}\n' "$st" >> "$rec/timings.jsonl"
done
rm -rf "$tmp/repo/runs/ltdata"
: > "$tmp/calls"
STATE=$tmp/state-lt5 DATA=lt FULL_RUN=1 FROM_RECORDS=records "$here/headline.sh" > "$tmp/out15" 2>&1 || { cat "$tmp/out15"; fail "FROM_RECORDS failed"; }
grep -q 'counts lt\|config configs/lt.toml\|config configs/apa.toml\|runs/ltdata/lt/best\|runs/ltdata/apa/best\|select --run runs/ltdata/lt\|select --run runs/ltdata/apa' "$tmp/calls" \
  && fail "FROM_RECORDS reran a restored step: $(cat "$tmp/calls")"
[ "$(cat "$tmp/repo/runs/ltdata/apa/eval/eval.json")" = '{"apa":1}' ] || fail "APA's evaluation was not restored"
head -n1 "$tmp/calls" | grep -q '^compare --exposed runs/ltdata/apa/eval --reference runs/ltdata/lt/eval ' || fail "FROM_RECORDS: first call $(head -n1 "$tmp/calls")"
grep -q '^train --config configs/full.toml --set train.out=runs/ltdata/full$' "$tmp/calls" || fail "FROM_RECORDS: no FULL run"
grep -q '"step":"compare:lt","status":"done","wall_s":60' "$tmp/state-lt5/timings.jsonl" && fail "a step that reruns kept its recorded line"
[ "$(grep -c '"wall_s":60' "$tmp/state-lt5/timings.jsonl")" -eq 6 ] || fail "expected the 6 restored steps' lines: $(cat "$tmp/state-lt5/timings.jsonl")"
echo '{"mine":1}' > "$tmp/repo/runs/ltdata/lt/eval/eval.json"
STATE=$tmp/state-lt6 DATA=lt FROM_RECORDS=records "$here/headline.sh" > "$tmp/out16" 2>&1 || fail "FROM_RECORDS second run failed"
[ "$(cat "$tmp/repo/runs/ltdata/lt/eval/eval.json")" = '{"mine":1}' ] || fail "FROM_RECORDS overwrote an evaluation"
STATE=$tmp/state-lt7 DATA=lt FROM_RECORDS=nowhere "$here/headline.sh" > /dev/null 2>&1 && fail "a missing FROM_RECORDS must be refused"
#    With FULL's record too (DATA=lt FULL_RUN=1, or DATA=full), nothing is trained, selected,
#    evaluated or generated: only the comparisons and the report run.
mkdir -p "$rec/full" && echo '{"full":1}' > "$rec/full/eval.json"
for d in lt full; do
  rm -rf "$tmp/repo/runs/ltdata" "$tmp/repo/runs/lt" "$tmp/repo/runs/apa" "$tmp/repo/runs/full"
  : > "$tmp/calls"
  STATE=$tmp/state-rec-$d DATA=$d FULL_RUN=1 FROM_RECORDS=records "$here/headline.sh" > "$tmp/out-rec-$d" 2>&1 || { cat "$tmp/out-rec-$d"; fail "FROM_RECORDS with FULL ($d) failed"; }
  grep -v '^compare \|^report ' "$tmp/calls" && fail "FROM_RECORDS with FULL ($d) ran more than the comparisons and the report"
  grep -q '^report --run full=runs/\(ltdata/\)\?full/eval ' "$tmp/calls" || fail "FROM_RECORDS with FULL ($d): report $(grep '^report' "$tmp/calls")"
done
#    With TRAIN_SEEDS the other seeds' runs need the demos and APA's grafts: the datagens and
#    the augment run (also where an earlier call marked them restored), seed 0's runs do not.
rm -rf "$tmp/repo/runs/ltdata"
STATE=$tmp/state-rec-seeds DATA=lt FULL_RUN=1 FROM_RECORDS=records "$here/headline.sh" > /dev/null 2>&1 || fail "FROM_RECORDS before TRAIN_SEEDS failed"
: > "$tmp/calls"
STATE=$tmp/state-rec-seeds DATA=lt FULL_RUN=1 TRAIN_SEEDS=1 FROM_RECORDS=records "$here/headline.sh" > "$tmp/out-seeds" 2>&1 || { cat "$tmp/out-seeds"; fail "FROM_RECORDS with TRAIN_SEEDS failed"; }
for want in '^datagen --tasks core --counts lt ' '^augment --config configs/apa.toml ' '^datagen --tasks core --counts full ' \
  '^train --config configs/lt.toml .*--set train.seed=1 --set train.out=runs/ltdata/lt_s1$' '^train --config configs/full.toml --set train.seed=1 '; do
  grep -q -- "$want" "$tmp/calls" || fail "FROM_RECORDS with TRAIN_SEEDS: no call matching $want: $(cat "$tmp/calls")"
done
grep -q 'train.out=runs/ltdata/lt$\|train.out=runs/ltdata/apa$\|train.out=runs/ltdata/full$' "$tmp/calls" && fail "FROM_RECORDS with TRAIN_SEEDS retrained seed 0"
# 11. A stop (SIGTERM) during a step logs the attempt as `interrupted`, leaves no marker and
#     stops the script.
: > "$tmp/calls"
if STATE=$tmp/state-stop FAKE_STOP="select --run runs/lt " "$here/headline.sh" > "$tmp/out17" 2>&1; then fail "a stopped run must not succeed"; fi
grep -q '"step":"select:lt","status":"interrupted"' "$tmp/state-stop/timings.jsonl" || fail "no interrupted line: $(cat "$tmp/state-stop/timings.jsonl")"
[ -f "$tmp/state-stop/done/select_lt" ] && fail "a stopped step has a marker"
grep -q '^eval' "$tmp/calls" && fail "a step ran after the stop"
DATA=nope "$here/headline.sh" > /dev/null 2>&1 && fail "an unknown DATA must be refused"
echo "headline.sh step logic: ok"
