#!/usr/bin/env bash
# Idempotent set-up of the Ray venv (.venv-ray, or $VLA_RAY_VENV) for `vla campaign run FILE
# --ray ADDRESS`: Ray from PyPI at the version pinned in scripts/requirements-ray.txt, kept out of
# the main venv (.venv, LIBERO's) so that one stays lean; nothing else in the project needs Ray.
# The campaign's steps still run the project's `vla` binaries, which find LIBERO through .venv.
# A second run with unchanged requirements does nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
log() { printf '[setup-ray] %s\n' "$*" >&2; }
# shellcheck source=scripts/pinned_venv.sh
. "$ROOT/scripts/pinned_venv.sh"
pinned_venv "${VLA_RAY_VENV:-$ROOT/.venv-ray}" "$ROOT/scripts/requirements-ray.txt" .vla-ray-requirements.sha256 \
  "import ray" 'import ray; print("ray", ray.__version__)'
