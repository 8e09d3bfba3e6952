#!/usr/bin/env bash
# Training-speed benchmark, Candle vs PyTorch, on the project's presets (tiny, small, libero128).
#
# Runs crates/model/examples/bench_model.rs (the Candle model: batch-1 chunk prediction through
# `Vla::predict`, then STEPS AdamW training steps at batch 32) and scripts/bench/torch_vla.py (the
# identical architecture in PyTorch: same parameter count, tokens, batch and optimiser, 2 threads;
# it builds the very VlaConfig that `bench_model --config-json PRESET` prints) back to back for each
# preset, ROUNDS times (alternating the order), printing /proc/loadavg around every run: the two
# cores are shared, so figures move with the load.
#
# PyTorch runs twice per preset and round, under each OpenMP setting of TORCH_OMP (default
# "default PASSIVE"): "default" = PyTorch's own OpenMP behaviour (OMP_WAIT_POLICY unset; its
# threads spin, which is fastest on a quiet machine and collapses when other jobs hold the cores)
# and "PASSIVE" = OMP_WAIT_POLICY=PASSIVE (threads sleep; robust under load). Both are reported,
# and the ratio line compares Candle with PyTorch's FASTER setting (higher median samples/s):
#   candle/pytorch samples/s ratio: tiny X, small Y, libero128 Z
# (medians over rounds; the lower one of an even count). The batch-1 chunk-prediction latency of
# Candle's `Vla::predict` is compared with PyTorch's faster (lower median) setting likewise.
#
# PyTorch is installed on first use into the git-ignored .venv-bench (PyPI's torch is the CUDA
# build, ~5 GB; it runs on the CPU), unless BENCH_VENV names an existing venv with torch.
#
# Usage: scripts/bench_train.sh [presets...]
#   env: STEPS (10), ROUNDS (1), INFER_CALLS (50), TORCH_OMP ("default PASSIVE"), BENCH_VENV
#   (.venv-bench), CARGO_TARGET_DIR (target)
set -euo pipefail
cd "$(dirname "$0")/.."

STEPS=${STEPS:-10}
ROUNDS=${ROUNDS:-1}
INFER_CALLS=${INFER_CALLS:-50}
read -r -a OMPS <<< "${TORCH_OMP:-default PASSIVE}"
PRESETS=("$@")
[ ${#PRESETS[@]} -eq 0 ] && PRESETS=(tiny small libero128)
VENV=${BENCH_VENV:-.venv-bench}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    echo "installing PyTorch into $VENV (PyPI's CUDA build, ~5 GB, once) ..."
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet torch numpy
fi
cargo build --release -q -p model --example bench_model
CANDLE=${CARGO_TARGET_DIR:-target}/release/examples/bench_model

for p in "${PRESETS[@]}"; do "$CANDLE" --config-json "$p" > "$OUT/config.$p.json"; done

run_candle() { # preset round
    echo "--- candle $1 (round $2) --- load $(cut -d' ' -f1-3 /proc/loadavg)"
    "$CANDLE" "$1" --train-steps "$STEPS" --infer-calls "$INFER_CALLS" | tee "$OUT/candle.$1.$2"
}
run_torch() { # preset round omp
    echo "--- pytorch $1 (round $2, OpenMP $3) --- load $(cut -d' ' -f1-3 /proc/loadavg)"
    local env=(-u OMP_WAIT_POLICY)
    [ "$3" != default ] && env=(OMP_WAIT_POLICY="$3")
    env "${env[@]}" "$VENV/bin/python" scripts/bench/torch_vla.py "$1" --config-json "$OUT/config.$1.json" \
        --steps "$STEPS" --infer-calls "$INFER_CALLS" --threads 2 | tee "$OUT/torch-$3.$1.$2"
    echo "load after: $(cat /proc/loadavg)"
}

for ((round = 1; round <= ROUNDS; round++)); do
    for p in "${PRESETS[@]}"; do
        if ((round % 2)); then
            run_candle "$p" "$round"
            for o in "${OMPS[@]}"; do run_torch "$p" "$round" "$o"; done
        else
            for ((i = ${#OMPS[@]} - 1; i >= 0; i--)); do run_torch "$p" "$round" "${OMPS[i]}"; done
            run_candle "$p" "$round"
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
# better a b more|less: 1 if a is better than b (or b is missing)
better() { awk -v a="$1" -v b="$2" -v m="$3" 'BEGIN {if (b == "" || b == "nan") print 1; else if (a == "nan") print 0; else print (m == "more" ? a + 0 > b + 0 : a + 0 < b + 0)}'; }

echo
echo "=== summary (medians over $ROUNDS round(s), $STEPS training steps, batch 32, 2 threads; PyTorch OpenMP: ${OMPS[*]}) ==="
line=""
lat_line=""
for p in "${PRESETS[@]}"; do
    cp_=$(value params "$OUT"/candle."$p".* | awk 'NR == 1')
    cs=$(value train_sps "$OUT"/candle."$p".* | median)
    cc=$(value cpu_sps "$OUT"/candle."$p".* | median)
    ci=$(value infer_ms "$OUT"/candle."$p".* | median)
    echo "$p: candle: $cp_ parameters; training $cs samples/s, $cc per CPU-second; batch-1 chunk prediction $ci ms"
    best_s="" best_so="" best_i="" best_io=""
    for o in "${OMPS[@]}"; do
        tp_=$(value params "$OUT"/torch-"$o"."$p".* | awk 'NR == 1')
        ts=$(value train_sps "$OUT"/torch-"$o"."$p".* | median)
        tc=$(value cpu_sps "$OUT"/torch-"$o"."$p".* | median)
        ti=$(value infer_ms "$OUT"/torch-"$o"."$p".* | median)
        [ "$cp_" = "$tp_" ] && same="equal" || same="DIFFERENT"
        echo "$p: pytorch OpenMP $o: $tp_ parameters ($same); training $ts samples/s, $tc per CPU-second; batch-1 chunk prediction $ti ms; candle/pytorch samples/s $(ratio "$cs" "$ts"), per CPU-second $(ratio "$cc" "$tc")"
        if [ "$(better "$ts" "$best_s" more)" = 1 ]; then best_s=$ts best_so=$o; fi
        if [ "$(better "$ti" "$best_i" less)" = 1 ]; then best_i=$ti best_io=$o; fi
    done
    echo "$p: against PyTorch's faster setting: training $cs vs $best_s samples/s (OpenMP $best_so), ratio $(ratio "$cs" "$best_s"); batch-1 chunk prediction $ci vs $best_i ms (OpenMP $best_io), pytorch/candle $(ratio "$best_i" "$ci")"
    line="$line${line:+, }$p $(ratio "$cs" "$best_s")"
    lat_line="$lat_line${lat_line:+, }$p $ci vs $best_i"
done
echo "load at the end: $(cat /proc/loadavg)"
echo "batch-1 chunk prediction ms, candle vs pytorch (faster setting): $lat_line"
echo "candle/pytorch samples/s ratio: $line"
