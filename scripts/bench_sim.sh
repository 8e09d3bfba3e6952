#!/usr/bin/env bash
# Benchmark of the simulator bridge: steps/s through the Rust bridge (`vla sim-check`) and for the
# same loop in plain Python, same task and render settings, alternating runs (best of 3 each), then
# total steps/s with 2 worker processes. Last line: `bridge/python steps ratio: X`.
# Usage: scripts/bench_sim.sh [--fast-render] [--steps N]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
STEPS=200; FAST=""
while [ $# -gt 0 ]; do
  case "$1" in
    --fast-render) FAST="--fast-render" ;;
    --steps) STEPS="$2"; shift ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done
VLA=target/release/vla
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg); steps $STEPS; ${FAST:-default render}; 128x128 agentview"
best_rust=0; best_py=0
for i in 1 2 3; do
  r=$($VLA sim-check --steps "$STEPS" $FAST 2>/dev/null | sed -n 's/^total: \([0-9.]*\) steps.*/\1/p')
  p=$(.venv/bin/python scripts/bench_sim.py --steps "$STEPS" $FAST 2>/dev/null | sed -n 's/^python: \([0-9.]*\) steps.*/\1/p')
  echo "run $i: bridge $r steps/s, python $p steps/s (load $(cut -d' ' -f1 /proc/loadavg))"
  best_rust=$(python3 -c "print(max($best_rust, $r))"); best_py=$(python3 -c "print(max($best_py, $p))")
done
w=$($VLA sim-check --steps "$STEPS" $FAST --workers 2 2>/dev/null | sed -n 's/^total: \([0-9.]*\) steps.*/\1/p')
echo "bridge best: $best_rust steps/s; python best: $best_py steps/s"
echo "2 worker processes: $w steps/s in total"
python3 -c "print(f'bridge/python steps ratio: {$best_rust / $best_py:.3f}')"
