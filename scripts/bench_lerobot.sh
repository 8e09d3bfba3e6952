#!/usr/bin/env bash
# The LeRobot reader's random frame reads on rendered LIBERO frames, beside our HDF5 reader and
# the training rate they feed: `vla datagen` renders a few 256 px demos, LeRobot's own writer
# turns them into AV1 and H.264 video datasets (scripts/bench/lerobot_video.py), `vla convert`
# exports them as PNG-in-parquet, and `examples/bench_lerobot` reads each with its cache off
# (every read a miss, as on a dataset far larger than the cache) and on. Figures are printed,
# never asserted; docs/measured.md keeps them.
#   scripts/bench_lerobot.sh [--out DIR] [--reads N]
# Needs scripts/setup.sh and scripts/setup_lerobot.sh (run here when missing).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=runs/lerobot-bench
READS=1000
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT=$2; shift 2 ;;
    --reads) READS=$2; shift 2 ;;
    *) echo "usage: $0 [--out DIR] [--reads N]" >&2; exit 2 ;;
  esac
done
cd "$ROOT"
[ -x target/release/vla ] || bash scripts/setup.sh
bash scripts/setup_lerobot.sh
LEROBOT_PY=${VLA_LEROBOT_VENV:-$ROOT/.venv-lerobot}/bin/python
cargo build --release -q -p data --example bench_lerobot
BENCH=target/release/examples/bench_lerobot
mkdir -p "$OUT"
DEMOS="$OUT/hdf5-256"
# T1 at LeRobot's LIBERO size; datagen skips what is already recorded.
target/release/vla datagen --tasks core:1 --counts 3 --image-size 256 --workers 1 --fast-render --seed 5 --out "$DEMOS" >"$OUT/datagen.log" 2>&1
H5=$(ls "$DEMOS"/*_demo.hdf5 | head -1)
.venv/bin/python scripts/bench/lerobot_video.py frames "$H5" "$OUT/frames.npz"
for kind in av1 h264; do
  [ -f "$OUT/lr-$kind/meta/info.json" ] || "$LEROBOT_PY" scripts/bench/lerobot_video.py write "$OUT/frames.npz" "$OUT/lr-$kind" "$kind" >"$OUT/write-$kind.log" 2>&1
done
[ -f "$OUT/export/meta/info.json" ] || target/release/vla convert --from libero-hdf5 "$DEMOS" --to lerobot "$OUT/export" >/dev/null
for src in "$OUT/lr-av1" "$OUT/lr-h264" "$OUT/export" "$H5"; do
  "$BENCH" "$src" --reads "$READS"
done
