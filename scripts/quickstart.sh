#!/usr/bin/env bash
# The quickstart: a policy trained and evaluated closed loop in LIBERO on this machine, in about
# 20 minutes on a set-up 2-core CPU, then the shipped reference policy for comparison.
#   1. set the machine up (scripts/setup.sh) and smoke-test the simulator bridge;
#   2. a small long-tail dataset of three Core tasks from the scripted experts, recorded with DART
#      noise: 10 demos of the head task T3, 6 of T4, 4 of T7 (vla datagen);
#   3. fine-tune the libero128 policy (128 px agentview + wrist, proprio, 8-action chunks) from the
#      shipped pretraining checkpoint models/pretrain for 1,500 steps (configs/quickstart.toml);
#   4. closed-loop evaluation on 15 official init states of each of the three tasks, printing the
#      success / phase table with 95% intervals;
#   5. the shipped reference policy models/core-full on 3 init states of every Core task.
# Why this recipe: each of its parts (chunks, wrist camera, proprio, 128 px, DART demos, median
# decoding) was needed for the policies that work; the 64 px single-step preset this script used
# to train scored 0/20. The minutes go to training it: APA's augmentation step is not run here
# (configs/apa.toml runs it), and the paper's long tail stays in the demo counts.
# Everything lands in data/quickstart_dart and runs/quickstart_lt (git-ignored). Rerunning
# continues where a killed run stopped (datagen, training and eval are resumable). Each stage's
# wall time is printed at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
VLA=target/release/vla
CFG=configs/quickstart.toml
DATA=data/quickstart_dart
RUN=runs/quickstart_lt
export RUST_LOG=${RUST_LOG:-info}

TIMES=()
stage_start=$SECONDS
stage_done() { TIMES+=("$(printf '%-34s %5d s' "$1" $((SECONDS - stage_start)))"); stage_start=$SECONDS; }

echo "== 1. set-up and simulator smoke run"
bash scripts/setup.sh
$VLA sim-check --steps 20 --fast-render
stage_done "1. setup + sim-check"

echo "== 2. long-tail DART dataset: T3 x 10 (head), T4 x 6, T7 x 4"
$VLA datagen --tasks core:3,4,7 --counts 10,6,4 --out $DATA --workers 2 --fast-render --seed 0 --dart 0.25
$VLA inspect $DATA
stage_done "2. datagen (20 demos)"

echo "== 3. fine-tuning the libero128 policy from models/pretrain"
if [ -f $RUN/last ]; then
  target/release/train --config $CFG --resume
else
  target/release/train --config $CFG
fi
stage_done "3. training (1,500 steps)"

echo "== 4. closed-loop evaluation of the policy just trained (its config's [eval])"
$VLA eval --checkpoint $RUN/last --out $RUN/eval
stage_done "4. eval (3 tasks x 15 episodes)"

# The shipped reference policy (models/core-full, trained on LIBERO-Core-FULL; its README says
# how): a few official init states per task, with the protocol the checkpoint records.
REF=models/core-full
if [ -f $REF/model.safetensors ]; then
  echo "== 5. closed-loop evaluation of the shipped reference policy ($REF)"
  $VLA eval --checkpoint $REF --tasks core --episodes 3 --seeds 0 --workers 2 --out $RUN/eval-core-full
  stage_done "5. eval models/core-full (30 ep.)"
fi

echo
echo "== results: the quickstart policy, fine-tuned on 20 demos of T3, T4, T7 ($RUN/eval/eval.md)"
sed -n '1,/^episodes:/p' $RUN/eval/eval.md
# The pooled figure over its episodes, with a Wilson 95% interval (the table gives one per task).
awk '/"success":true/ {k++} /"success":(true|false)/ {n++}
  END { if (n == 0) exit; z = 1.96; p = k / n; d = 1 + z * z / n;
        c = (p + z * z / (2 * n)) / d; h = z * sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d;
        printf "all episodes: %d / %d = %.1f %% (Wilson 95%% CI %.1f-%.1f %%)\n", k, n, 100 * p, 100 * (c - h), 100 * (c + h) }' \
  $RUN/eval/episodes.jsonl
if [ -f $RUN/eval-core-full/eval.md ]; then
  echo "== results: the shipped reference policy $REF ($RUN/eval-core-full/eval.md)"
  sed -n '1,/^episodes:/p' $RUN/eval-core-full/eval.md
fi
echo "== wall time per stage (load now: $(cut -d' ' -f1-3 /proc/loadavg))"
printf '%s\n' "${TIMES[@]}"
echo "quickstart done: checkpoint $RUN/last"
