#!/usr/bin/env bash
# Idempotent set-up of the Ray venv (.venv-ray, or $VLA_RAY_VENV) for `vla campaign run FILE
# --ray ADDRESS`: Ray from PyPI at the version pinned in scripts/requirements-ray.txt, kept out of
# the main venv (.venv, LIBERO's) so that one stays lean; nothing else in the project needs Ray.
# The campaign's steps still run the project's `vla` binaries, which find LIBERO through .venv.
# A second run with unchanged requirements does nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="${VLA_RAY_VENV:-$ROOT/.venv-ray}"
REQ="$ROOT/scripts/requirements-ray.txt"
STAMP="$VENV/.vla-ray-requirements.sha256"
log() { printf '[setup-ray] %s\n' "$*" >&2; }
want=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/python" ]; then
  log "ray venv up to date ($VENV)"
  exit 0
fi
PY=${PYTHON:-python3}
log "creating $VENV with $($PY --version)"
# A venv whose creation was cut short (python linked, pip not yet installed) is made again.
if ! { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -m pip --version >/dev/null 2>&1; }; then
  "$PY" -m venv --clear "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
"$VENV/bin/python" -c "import ray" >/dev/null
echo "$want" > "$STAMP"
log "ray venv ready ($("$VENV/bin/python" -c 'import ray; print("ray", ray.__version__)'))"
