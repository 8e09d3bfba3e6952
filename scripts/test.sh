#!/usr/bin/env bash
# All tests: sets the machine up first (scripts/setup.sh), then runs the whole workspace's tests
# in the release profile (a debug Candle step is ~50x slower). Tests that drive the simulator run
# the real LIBERO through the project's venv. Then the step logic of the experiment scripts
# (a fake `vla`, no simulator).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export RUST_BACKTRACE=1
cargo test --release --workspace "$@"
bash scripts/experiments/test_headline.sh
