# Sourced by test_headline.sh and test_pretrain.sh: a scratch checkout with the experiment
# scripts and the configs (its runs/ and records are ours to change), a fake `vla` that records
# its arguments in $FAKE_CALLS (what a wrapper passes to `vla campaign run`), and the real one
# (target/release/vla, built by cargo; the test fails without it) for `--dry-run`s of the
# campaign a wrapper asks for. Sets src, tmp (removed on exit), here (the scratch
# scripts/experiments), repo, FAKE, REAL, FAKE_CALLS, fail MESSAGE and calls (the one recorded
# call, after emptying the record: `calls ENV... SCRIPT`).
set -euo pipefail
src=$(cd "$(dirname "$0")/../.." && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
repo=$tmp/repo
mkdir -p "$repo/scripts/experiments"
cp "$src"/scripts/experiments/{headline,pretrain}.sh "$repo/scripts/experiments/"
cp -r "$src/configs" "$repo/"
here=$repo/scripts/experiments
fail() { echo "FAIL: $*" >&2; exit 1; }
REAL=$src/target/release/vla
[ -x "$REAL" ] || fail "$REAL not found: cargo build --release first"

FAKE=$tmp/vla
cat > "$FAKE" <<'SCRIPT'
#!/usr/bin/env bash
echo "$*" >> "$FAKE_CALLS"
SCRIPT
chmod +x "$FAKE"
export FAKE_CALLS=$tmp/calls
unset STATE DATA FULL_RUN FROM_RECORDS TRAIN_SEEDS EPISODES SEEDS DRY_RUN FULL_REF COUNTS OUT NOTES FORCE

# calls [VAR=VALUE...] SCRIPT: runs SCRIPT with the fake vla and prints the one call it made.
calls() {
  : > "$FAKE_CALLS"
  env VLA="$FAKE" "$@" > "$tmp/out" 2>&1 || { cat "$tmp/out" >&2; fail "$* failed"; }
  [ "$(wc -l < "$FAKE_CALLS")" -eq 1 ] || fail "$*: expected one vla call: $(cat "$FAKE_CALLS")"
  cat "$FAKE_CALLS"
}
