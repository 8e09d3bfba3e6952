#!/usr/bin/env bash
# Optional, idempotent: a separate venv with LeRobot from PyPI (.venv-lerobot, pinned in
# scripts/requirements-lerobot.txt) for the LeRobot interop tests (crates/data/tests/lerobot_interop.rs)
# and for users who want to open our exports with LeRobotDataset. Kept apart from .venv because
# LeRobot pulls PyTorch (PyPI's CUDA build here, several GB) and its own numpy / av stack.
# lerobot 0.4.4 is the newest release that runs on Python 3.11 (0.5+ needs 3.12); it reads and
# writes dataset format v3.0. A second run with unchanged requirements does nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
log() { printf '[setup_lerobot] %s\n' "$*" >&2; }

# shellcheck source=scripts/pinned_venv.sh
. "$ROOT/scripts/pinned_venv.sh"
pinned_venv "${VLA_LEROBOT_VENV:-$ROOT/.venv-lerobot}" "$ROOT/scripts/requirements-lerobot.txt" .vla-requirements.sha256 \
  "from lerobot.datasets.lerobot_dataset import LeRobotDataset" \
  'import lerobot, importlib.metadata as m; print("lerobot", m.version("lerobot"))'
