#!/usr/bin/env bash
# All tests: sets the machine up first (scripts/setup.sh), then runs the whole workspace's tests
# (every crate's, and the root package's tests/: the programs end to end; two binaries at a time
# on 2 cores, scripts/test_lanes.py) in the release profile
# (a debug Candle step is ~50x slower), including the ones a plain `cargo test` skips because
# they need the venv (`#[ignore = "needs scripts/setup.sh (LIBERO venv)"]`: they drive the real
# LIBERO, h5py or safetensors through the project's venv, found by crates/test-support's venv.rs:
# $VLA_VENV, else .venv). Then what the experiment scripts pass to `vla campaign run` (a fake
# `vla`, and dry-runs of the real one built by setup.sh; no simulator). Arguments go to cargo
# (e.g. `-p train`).
#
# Without the venv, `cargo test --release --workspace` alone runs every other test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The Ray venv (.venv-ray) for tests/campaign.rs's run on a local Ray cluster; idempotent.
bash scripts/setup_ray.sh
# LeRobot's own library in a venv of its own (.venv-lerobot) for the interop tests
# (crates/data/tests/lerobot_interop.rs), which fail, never skip, without it.
bash scripts/setup_lerobot.sh
export RUST_BACKTRACE=1
# Format and lint first (fails fast, before the long tests): rustfmt.toml's style, clippy's
# default lints as errors.
# Without them, a CI run (VLA_CI=1, set by .ci/run) fails; a developer's run warns and goes on.
if cargo fmt --version >/dev/null 2>&1 && cargo clippy --version >/dev/null 2>&1; then
  cargo fmt --all --check
  cargo clippy --workspace --all-targets --release -- -D warnings
elif [ "${VLA_CI:-0}" = 1 ]; then
  echo "[test] rustfmt or clippy is not installed (rustup component add rustfmt clippy): CI needs format and lint checked" >&2
  exit 1
else
  echo "[test] WARNING: rustfmt or clippy is not installed (rustup component add rustfmt clippy): format and lint NOT checked" >&2
fi
# The test binaries in parallel lanes (scripts/test_lanes.py: cargo runs them one at a time,
# and most use about one core), then the doc tests (which cargo runs apart anyway). Run by the
# venv's interpreter, not a pyenv shim: the shim puts its own directories in front of PATH, and
# pyo3's build script, which watches PATH, would rebuild pyo3 and everything above it twice.
# Arguments pick packages instead of the whole workspace (`--workspace` would override `-p`).
SEL=("$@"); [ $# -gt 0 ] || SEL=(--workspace)
"${VLA_VENV:-.venv}/bin/python" scripts/test_lanes.py --release "${SEL[@]}" -- --include-ignored
# The doc tests with the whole workspace only (`--doc` refuses a package without a library, e2e).
[ $# -gt 0 ] || cargo test --release --workspace --doc
# The data crate as `policy` and the Python wheel build it: without the `lerobot` feature.
[ $# -gt 0 ] || cargo test --release -p data --no-default-features --lib
bash scripts/experiments/test_headline.sh
bash scripts/experiments/test_pretrain.sh
