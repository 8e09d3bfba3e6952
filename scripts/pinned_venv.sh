# Sourced by the setup scripts of the optional venvs (setup_ray.sh, setup_lerobot.sh): one
# idempotent way to make a venv from a pinned requirements file. The venv is up to date when
# its stamp holds the requirements' sha256; otherwise it is (re)made and the stamp written last,
# so a run cut short is redone. Needs `log` from the caller.
#
# pinned_venv VENV REQUIREMENTS STAMP_NAME CHECK_PY VERSION_PY
#   CHECK_PY: Python that must run in the new venv (an import) before the stamp is written;
#   VERSION_PY: Python that prints what was installed, for the log.
pinned_venv() {
  local venv=$1 req=$2 stamp="$1/$3" check=$4 version=$5 want py
  want=$(sha256sum "$req" | cut -d' ' -f1)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; then
    log "venv up to date ($venv)"
    return 0
  fi
  py=${PYTHON:-python3}
  log "creating $venv with $($py --version)"
  # A venv whose creation was cut short (python linked, pip not yet installed) is made again.
  if ! { [ -x "$venv/bin/python" ] && "$venv/bin/python" -m pip --version >/dev/null 2>&1; }; then
    "$py" -m venv --clear "$venv"
  fi
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
  "$venv/bin/python" -c "$check" >/dev/null
  echo "$want" > "$stamp"
  log "venv ready: $("$venv/bin/python" -c "$version")"
}
