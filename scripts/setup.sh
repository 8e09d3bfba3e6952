#!/usr/bin/env bash
# One-step, idempotent set-up of a fresh machine: Debian packages (HDF5, EGL/Mesa for offscreen
# rendering), the project's Python venv (.venv, pinned in scripts/requirements.txt) and the release
# binaries, and the vla_lt Python package (python/, a maturin wheel) installed into the venv. A
# second run skips everything already done.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

log() { printf '[setup] %s\n' "$*" >&2; }

# --- Debian packages -------------------------------------------------------------------------
# libdav1d-dev: the AV1 decoder the LeRobot video reader links (crates/data/src/lerobot/av1.rs).
# nasm: OpenH264's x86 assembly (the H.264 reader's decoder is built from source; without nasm
# it builds in plain C, slower).
APT_PKGS=(libhdf5-dev libdav1d-dev nasm pkg-config libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libglvnd0 libopengl0 fonts-dejavu-core)
missing=()
for p in "${APT_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  log "installing Debian packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
else
  log "Debian packages present"
fi

# --- Python venv -----------------------------------------------------------------------------
VENV="${VLA_VENV:-$ROOT/.venv}"
REQ="$ROOT/scripts/requirements.txt"
STAMP="$VENV/.vla-requirements.sha256"
want=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/python" ]; then
  log "venv up to date ($VENV)"
else
  PY=${PYTHON:-python3}
  log "creating venv $VENV with $($PY --version)"
  # A venv whose creation was cut short (python linked, pip not yet installed) is made again.
  if ! { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -m pip --version >/dev/null 2>&1; }; then
    "$PY" -m venv --clear "$VENV"
  fi
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
  # LIBERO must import without prompts or downloads.
  MUJOCO_GL=egl "$VENV/bin/python" -c "import libero.libero.envs, h5py, safetensors" 2>/dev/null
  echo "$want" > "$STAMP"
  log "venv ready"
fi

# --- Rust build ------------------------------------------------------------------------------
if [ "${VLA_SKIP_BUILD:-0}" != "1" ]; then
  log "building release binaries (cargo build --release)"
  cargo build --release --quiet --workspace --bins
fi

# --- Python package (vla_lt) -----------------------------------------------------------------
# Its own cargo workspace (python/Cargo.toml says why); the wheel is reinstalled only when it
# changed, so a second run costs a no-op cargo build.
if [ "${VLA_SKIP_BUILD:-0}" != "1" ]; then
  log "building the vla_lt wheel (maturin)"
  (cd python && CARGO_TARGET_DIR="$ROOT/target" "$VENV/bin/maturin" build --release --quiet --out "$ROOT/target/wheels" >/dev/null)
  WHEEL=$(ls -t "$ROOT"/target/wheels/vla_lt-*.whl | head -1)
  WSTAMP="$VENV/.vla-wheel.sha256"
  # The wheel's extension module, not the zip (whose timestamps change with every build).
  wsum=$("$VENV/bin/python" -c "import sys, zipfile, hashlib; z = zipfile.ZipFile(sys.argv[1]); print(hashlib.sha256(b''.join(z.read(n) for n in sorted(z.namelist()) if not n.endswith('RECORD'))).hexdigest())" "$WHEEL")
  if [ -f "$WSTAMP" ] && [ "$(cat "$WSTAMP")" = "$wsum" ] && "$VENV/bin/python" -c "import vla_lt" 2>/dev/null; then
    log "vla_lt wheel up to date"
  else
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps --force-reinstall "$WHEEL"
    echo "$wsum" > "$WSTAMP"
    log "vla_lt installed from $WHEEL"
  fi
fi
log "done: binaries in target/release (vla, train), vla_lt in the venv"
