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

VENV="${VLA_LEROBOT_VENV:-$ROOT/.venv-lerobot}"
REQ="$ROOT/scripts/requirements-lerobot.txt"
STAMP="$VENV/.vla-requirements.sha256"
want=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/python" ]; then
  log "venv up to date ($VENV)"
  exit 0
fi
PY=${PYTHON:-python3}
log "creating $VENV with $($PY --version)"
if ! { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -m pip --version >/dev/null 2>&1; }; then
  "$PY" -m venv --clear "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
"$VENV/bin/python" -c "from lerobot.datasets.lerobot_dataset import LeRobotDataset" >/dev/null
echo "$want" > "$STAMP"
log "venv ready: $("$VENV/bin/python" -c 'import lerobot, importlib.metadata as m; print("lerobot", m.version("lerobot"))')"
