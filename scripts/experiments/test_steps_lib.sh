# Sourced by test_headline.sh and test_pretrain.sh: a scratch checkout with the experiment
# scripts and the configs (its runs/ is ours to change), and a fake `vla` that records its
# arguments in $FAKE_CALLS, exits 3 on a call containing $FAKE_FAIL, and on one containing
# $FAKE_STOP sends SIGTERM to the script that called it (a stop during that step); `eval` and
# `compare` leave their --out directory's main file (eval.json, compare.md) when it is not there.
# Sets src, tmp (removed on exit), here (the scratch scripts/experiments), VLA, STATE, FAKE_CALLS
# and fail MESSAGE.
set -euo pipefail
src=$(cd "$(dirname "$0")/../.." && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/repo/scripts/experiments"
cp "$src"/scripts/experiments/{headline,pretrain,steps}.sh "$tmp/repo/scripts/experiments/"
cp -r "$src/configs" "$tmp/repo/"
here=$tmp/repo/scripts/experiments
fail() { echo "FAIL: $*" >&2; exit 1; }

cat > "$tmp/vla" <<'FAKE'
#!/usr/bin/env bash
echo "$*" >> "$FAKE_CALLS"
if [ -n "${FAKE_FAIL:-}" ] && [[ "$*" == *"$FAKE_FAIL"* ]]; then exit 3; fi
if [ -n "${FAKE_STOP:-}" ] && [[ "$*" == *"$FAKE_STOP"* ]]; then kill -TERM "$PPID"; exit 143; fi
cmd=$1 out=
while [ $# -gt 0 ]; do if [ "$1" = --out ]; then out=$2; fi; shift; done
case $cmd in eval) file=eval.json ;; compare) file=compare.md ;; *) file= ;; esac
if [ -n "$file" ] && [ -n "$out" ] && [ ! -e "$out/$file" ]; then mkdir -p "$out" && echo "$cmd" > "$out/$file"; fi
exit 0
FAKE
chmod +x "$tmp/vla"
export VLA=$tmp/vla STATE=$tmp/state FAKE_CALLS=$tmp/calls
