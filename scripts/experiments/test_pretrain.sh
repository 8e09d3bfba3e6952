#!/usr/bin/env bash
# Tests pretrain.sh, the wrapper that maps its environment onto `vla campaign run
# configs/campaign/pretrain.toml`, in seconds: with a fake `vla`, the exact `--set` overrides of
# STATE, COUNTS, EPISODES, OUT, NOTES, FORCE and DRY_RUN; with the real one, a dry-run of what it
# asks for, whose four steps carry them (the data root and run read from configs/pretrain.toml).
source "$(dirname "$0")/test_steps_lib.sh"
P=$here/pretrain.sh
want() { [ "$1" = "$2" ] || fail "expected: $2
got:      $1"; }

want "$(calls "$P")" "campaign run configs/campaign/pretrain.toml"
want "$(calls STATE=s COUNTS=5 EPISODES=3 OUT=models/p NOTES=notes.md FORCE=1 DRY_RUN=1 "$P")" \
  "campaign run configs/campaign/pretrain.toml --set campaign.state=s --set datagen.pretrain.counts=\"5\" --set evaluation.pretrain.episodes=3 --set export.pretrain.out=models/p --set export.pretrain.args=[\"--notes\",\"notes.md\",\"--force\"] --dry-run"
want "$(calls FORCE=1 "$P")" "campaign run configs/campaign/pretrain.toml --set export.pretrain.args=[\"--force\"]"

out=$(COUNTS=5 EPISODES=3 NOTES=notes.md FORCE=1 DRY_RUN=1 VLA=$REAL "$P" 2>&1) || { echo "$out"; fail "the dry-run failed"; }
echo "$out" | grep -q '^run    datagen:pretrain .* vla datagen --tasks pretrain --counts 5 --out data/libero_pretrain --workers 2 --fast-render --seed 11 --dart 0.25 --max-attempts 12$' \
  || fail "datagen: $out"
echo "$out" | grep -q '^run    train:pretrain .* vla train --config configs/pretrain.toml$' || fail "train: $out"
echo "$out" | grep -q '^run    eval:pretrain .* vla eval --checkpoint runs/pretrain/last --out runs/pretrain/eval --episodes 3 --seeds 0 --workers 2$' \
  || fail "eval: $out"
echo "$out" | grep -q '^run    export:pretrain .* vla export --checkpoint runs/pretrain/last --out models/pretrain --eval runs/pretrain/eval --notes notes.md --force$' \
  || fail "export: $out"
[ -e "$repo/runs" ] && fail "a dry-run wrote into runs/"
echo "pretrain.sh -> vla campaign run: ok"
