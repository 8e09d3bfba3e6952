#!/usr/bin/env bash
# Tests pretrain.sh's steps in a second, without the simulator or training: a fake `vla` records
# its arguments and fails once on a chosen step. Checks the four steps and their arguments (the
# data root and run directory read from configs/pretrain.toml), that a failed step stops the
# script and a rerun continues there, that train resumes once its run has a `last` checkpoint,
# that the export replaces an existing OUT only with FORCE=1, and that DRY_RUN=1 runs nothing.
source "$(dirname "$0")/test_steps_lib.sh"

# 1. The evaluation fails: datagen and training are done, the export did not run.
if FAKE_FAIL="eval --checkpoint" "$here/pretrain.sh" > "$tmp/out1" 2>&1; then fail "a failing step must stop the script"; fi
sed -n 1p "$tmp/calls" | grep -qx 'datagen --tasks pretrain --counts 10 --out data/libero_pretrain --workers 2 --fast-render --seed 11 --dart 0.25 --max-attempts 12' \
  || fail "datagen: $(sed -n 1p "$tmp/calls")"
sed -n 2p "$tmp/calls" | grep -qx 'train --config configs/pretrain.toml' || fail "train: $(sed -n 2p "$tmp/calls")"
sed -n 3p "$tmp/calls" | grep -qx 'eval --checkpoint runs/pretrain/last --out runs/pretrain/eval --episodes 10 --seeds 0 --workers 2' \
  || fail "eval: $(sed -n 3p "$tmp/calls")"
grep -q '^export' "$tmp/calls" && fail "export ran after the failed evaluation"
grep -q '"step":"eval:pretrain","status":"failed"' "$STATE/timings.jsonl" || fail "no failed line"

# 2. DRY_RUN=1 calls nothing; with a `last` checkpoint, train would resume.
: > "$tmp/calls"
rm "$STATE/done/train_pretrain"
mkdir -p "$tmp/repo/runs/pretrain" && echo ckpt-00001000 > "$tmp/repo/runs/pretrain/last"
DRY_RUN=1 "$here/pretrain.sh" > "$tmp/out2"
[ -s "$tmp/calls" ] && fail "DRY_RUN called vla"
grep -q '^skip  datagen:pretrain' "$tmp/out2" || fail "DRY_RUN: datagen should be skipped"
grep -q '^run   train:pretrain: .*train --config configs/pretrain.toml --resume$' "$tmp/out2" || fail "train should resume: $(cat "$tmp/out2")"

# 3. The rerun resumes training, evaluates and exports; COUNTS and EPISODES reach their steps.
COUNTS=5 EPISODES=3 NOTES=notes.md "$here/pretrain.sh" > "$tmp/out3" 2>&1 || { cat "$tmp/out3"; fail "the rerun failed"; }
grep -q '^datagen' "$tmp/calls" && fail "the rerun repeated the datagen"
sed -n 1p "$tmp/calls" | grep -qx 'train --config configs/pretrain.toml --resume' || fail "rerun train: $(sed -n 1p "$tmp/calls")"
grep -q -- '^eval .* --episodes 3 ' "$tmp/calls" || fail "EPISODES did not reach eval"
tail -n1 "$tmp/calls" | grep -qx 'export --checkpoint runs/pretrain/last --out models/pretrain --eval runs/pretrain/eval --notes notes.md' \
  || fail "export: $(tail -n1 "$tmp/calls")"
python3 -c "import json,sys; [json.loads(l)['machine'] for l in open(sys.argv[1])]" "$STATE/timings.jsonl" || fail "timings lines without a machine"

# 4. A second export asks for FORCE=1 to replace OUT.
rm "$STATE/done/export_pretrain"; : > "$tmp/calls"
FORCE=1 "$here/pretrain.sh" > /dev/null 2>&1 || fail "FORCE=1 rerun failed"
grep -qx 'export --checkpoint runs/pretrain/last --out models/pretrain --eval runs/pretrain/eval --force' "$tmp/calls" || fail "FORCE: $(cat "$tmp/calls")"
echo "pretrain.sh step logic: ok"
