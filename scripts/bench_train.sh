#!/usr/bin/env bash
# Training-speed benchmark, Candle vs PyTorch, on the project's own `tiny` and `small` presets.
#
# Runs crates/model/examples/bench_model.rs (the Candle model: batch-1 7-token greedy decoding
# with the KV cache, then STEPS AdamW training steps at batch 32) and scripts/bench/torch_vla.py
# (the identical architecture in PyTorch: same parameter count, tokens, batch and optimiser, 2
# threads) back to back for each preset, ROUNDS times (alternating which goes first), printing
# /proc/loadavg around every run: the two cores are shared, so figures move with the load.
# Ends with the line `candle/pytorch samples/s ratio: tiny X, small Y` (medians over rounds; the
# lower one of an even count).
#
# PyTorch is installed on first use into the git-ignored .venv-bench (PyPI's torch is the CUDA
# build, ~5 GB; it runs on the CPU). Nothing else installs or uses it.
#
# PyTorch runs with OMP_WAIT_POLICY=PASSIVE (TORCH_OMP_WAIT_POLICY; empty = PyTorch's default):
# with its default spinning OpenMP threads, PyTorch collapses when other jobs hold the cores
# (measured at load 9: 5 vs 36 samples/s on tiny), so PASSIVE is its fair configuration here.
#
# Usage: scripts/bench_train.sh [presets...]   env: STEPS (10), ROUNDS (1), INFER_CALLS (50)
set -euo pipefail
cd "$(dirname "$0")/.."

STEPS=${STEPS:-10}
ROUNDS=${ROUNDS:-1}
INFER_CALLS=${INFER_CALLS:-50}
TORCH_OMP_WAIT_POLICY=${TORCH_OMP_WAIT_POLICY-PASSIVE}
PRESETS=("$@")
[ ${#PRESETS[@]} -eq 0 ] && PRESETS=(tiny small)
VENV=.venv-bench
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    echo "installing PyTorch into $VENV (PyPI's CUDA build, ~5 GB, once) ..."
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet torch numpy
fi
cargo build --release -q -p model --example bench_model
CANDLE=target/release/examples/bench_model

run_candle() { # preset round
    echo "--- candle $1 (round $2) --- load $(cut -d' ' -f1-3 /proc/loadavg)"
    "$CANDLE" "$1" --train-steps "$STEPS" --infer-calls "$INFER_CALLS" | tee "$OUT/candle.$1.$2"
}
run_torch() { # preset round
    echo "--- pytorch $1 (round $2, OMP_WAIT_POLICY=${TORCH_OMP_WAIT_POLICY:-default}) --- load $(cut -d' ' -f1-3 /proc/loadavg)"
    local env=()
    [ -n "$TORCH_OMP_WAIT_POLICY" ] && env=(OMP_WAIT_POLICY="$TORCH_OMP_WAIT_POLICY")
    env "${env[@]}" "$VENV/bin/python" scripts/bench/torch_vla.py "$1" --steps "$STEPS" --infer-calls "$INFER_CALLS" \
        --threads 2 | tee "$OUT/torch.$1.$2"
    echo "load after: $(cat /proc/loadavg)"
}

for ((round = 1; round <= ROUNDS; round++)); do
    for p in "${PRESETS[@]}"; do
        if ((round % 2)); then
            run_candle "$p" "$round"; run_torch "$p" "$round"
        else
            run_torch "$p" "$round"; run_candle "$p" "$round"
        fi
    done
done

# value KEY FILE...: the KEY=value fields of the *_RESULT lines, one per file.
value() {
    local key=$1; shift
    for f in "$@"; do grep -ho "_RESULT .*" "$f" | tr ' ' '\n' | sed -n "s/^$key=//p" | awk 'NR == 1'; done
}
median() { sort -g | awk '{v[NR] = $1} END {if (NR == 0) print "nan"; else print v[int((NR + 1) / 2)]}'; }
ratio() { awk -v a="$1" -v b="$2" 'BEGIN {if (b + 0 > 0) printf "%.2f", a / b; else print "nan"}'; }

echo
echo "=== summary (medians over $ROUNDS round(s), $STEPS training steps, batch 32, 2 threads) ==="
line=""
for p in "${PRESETS[@]}"; do
    cp_=$(value params "$OUT"/candle."$p".* | awk 'NR == 1')
    tp_=$(value params "$OUT"/torch."$p".* | awk 'NR == 1')
    cs=$(value train_sps "$OUT"/candle."$p".* | median)
    ts=$(value train_sps "$OUT"/torch."$p".* | median)
    cc=$(value cpu_sps "$OUT"/candle."$p".* | median)
    tc=$(value cpu_sps "$OUT"/torch."$p".* | median)
    ci=$(value infer_ms "$OUT"/candle."$p".* | median)
    ti=$(value infer_ms "$OUT"/torch."$p".* | median)
    [ "$cp_" = "$tp_" ] && same="equal" || same="DIFFERENT"
    echo "$p: parameters candle $cp_, pytorch $tp_ ($same)"
    echo "$p: training samples/s candle $cs, pytorch $ts; samples per CPU-second candle $cc, pytorch $tc (ratio $(ratio "$cc" "$tc"))"
    echo "$p: batch-1 7-token decode ms candle $ci, pytorch $ti (pytorch/candle $(ratio "$ti" "$ci"))"
    line="$line${line:+, }$p $(ratio "$cs" "$ts")"
done
echo "load at the end: $(cat /proc/loadavg)"
echo "candle/pytorch samples/s ratio: $line"
