#!/usr/bin/env bash
# The quickstart: the paper's method end to end at a small scale on this machine.
#   1. set the machine up (scripts/setup.sh) and smoke-test the simulator bridge;
#   2. a small long-tail LIBERO-Core dataset from the scripted experts (vla datagen);
#   3. APA: graft head-task approach segments onto the tail objects (vla augment);
#   4. train the tiny policy on the APA stream (train --config configs/quickstart.toml);
#   5. closed-loop evaluation of a few episodes per task, printing the success / phase table;
#   6. the same for the shipped reference policy models/core-full, and both tables one after the other.
# Everything lands in data/quickstart and runs/quickstart (git-ignored). Rerunning continues
# where a killed run stopped (datagen, augment and eval are resumable).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
VLA=target/release/vla
CFG=configs/quickstart.toml
export RUST_LOG=${RUST_LOG:-info}

echo "== 1. simulator smoke run"
$VLA sim-check --steps 20 --fast-render

echo "== 2. small long-tail dataset (24 demos over the 10 Core tasks)"
$VLA datagen --tasks core --counts 4,3,3,2,2,2,2,2,2,2 --out data/quickstart --workers 2 --fast-render --seed 0
$VLA inspect data/quickstart

if $VLA augment --help >/dev/null 2>&1; then
  echo "== 3. APA augmentation"
  $VLA augment --config $CFG --set data.augmented=data/quickstart_apa
  AUG=(--set data.augmented=data/quickstart_apa)
else
  AUG=()
fi

echo "== 4. training (tiny preset)"
if [ -f runs/quickstart/last ]; then
  target/release/train --config $CFG "${AUG[@]}" --resume
else
  target/release/train --config $CFG "${AUG[@]}"
fi

echo "== 5. closed-loop evaluation of the policy just trained"
$VLA eval --checkpoint runs/quickstart/last --tasks core --episodes 2 --seeds 0 --max-steps 200 --workers 2 --fast-render --out runs/quickstart/eval

# The shipped reference policy (models/core-full, trained on LIBERO-Core-FULL; its README says
# how): a few official init states per task, with the protocol the checkpoint records.
REF=models/core-full
if [ -f $REF/model.safetensors ]; then
  echo "== 6. closed-loop evaluation of the shipped reference policy ($REF)"
  $VLA eval --checkpoint $REF --tasks core --episodes 3 --seeds 0 --workers 2 --out runs/quickstart/eval-core-full
fi

echo
echo "== results: the 400-step quickstart policy (runs/quickstart/eval/eval.md)"
sed -n '1,/^episodes:/p' runs/quickstart/eval/eval.md
if [ -f runs/quickstart/eval-core-full/eval.md ]; then
  echo "== results: the shipped reference policy $REF (runs/quickstart/eval-core-full/eval.md)"
  sed -n '1,/^episodes:/p' runs/quickstart/eval-core-full/eval.md
fi
echo "quickstart done: checkpoint runs/quickstart/last"
