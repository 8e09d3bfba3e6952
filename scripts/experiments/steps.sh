# Sourced by the experiment scripts (headline.sh, pretrain.sh) from the repository root: resumable,
# timed steps. Set before sourcing: STATE (the step state directory); optionally VLA (default
# target/release/vla), DRY_RUN=1, RUNS (where train_args puts a run under another root; default
# runs).
#
# step NAME CMD... runs CMD unless $STATE/done/<NAME> exists, appends one JSON line per attempt
# to $STATE/timings.jsonl ({"step", "status", "wall_s", "started", "finished", "machine"}; a
# stop logs the attempt as `interrupted`), and marks NAME done when CMD succeeds; a CMD of
# `train_run CONFIG [SEED]` is printed resolved (fresh or --resume).

VLA=${VLA:-target/release/vla}
DRY_RUN=${DRY_RUN:-0}
LOG=$STATE/timings.jsonl
export RUST_LOG=${RUST_LOG:-info}

if [ "$DRY_RUN" != 1 ]; then
  [ -x "$VLA" ] || { echo "$VLA not found: build with scripts/setup.sh (cargo build --release)" >&2; exit 1; }
  mkdir -p "$STATE/done"
fi

marker() { echo "$STATE/done/${1//:/_}"; }

# machine_label: the CPU model, CPU count, widest SIMD level gemm can use and clock, e.g.
# "AMD EPYC, 2 CPUs, avx2, 2.0 GHz". Every timings line carries it: the same step's wall time
# differs by up to ~2.5x between machines of one kind (docs/measured.md), so a time means
# something only beside its machine.
machine_label() {
  local info=/proc/cpuinfo model simd=no-avx2 mhz
  model=$(grep -m1 '^model name' "$info" 2>/dev/null | cut -d: -f2- | tr -d '"\\' | sed 's/^ *//; s/ *$//')
  if grep -qw avx512f "$info" 2>/dev/null; then simd=avx512f; elif grep -qw avx2 "$info" 2>/dev/null; then simd=avx2; fi
  mhz=$(grep -m1 '^cpu MHz' "$info" 2>/dev/null | cut -d: -f2 | tr -d ' ')
  printf '%s, %s CPUs, %s' "${model:-unknown CPU}" "$(nproc)" "$simd"
  if [ -n "$mhz" ]; then awk -v m="$mhz" 'BEGIN { printf ", %.1f GHz", m / 1000 }'; fi
}
MACHINE=$(machine_label)

# log_attempt NAME STATUS T0 STARTED: one line of the timings log.
log_attempt() {
  printf '{"step":"%s","status":"%s","wall_s":%d,"started":"%s","finished":"%s","machine":"%s"}\n' \
    "$1" "$2" $(( $(date +%s) - $3 )) "$4" "$(date -u +%FT%TZ)" "$MACHINE" >> "$LOG"
}

# step NAME CMD...: run CMD unless NAME is done; log its wall time however it ends.
step() {
  local name=$1; shift
  local m; m=$(marker "$name")
  if [ -f "$m" ]; then
    echo "skip  $name (done $(cat "$m"))"
    return 0
  fi
  if [ "$DRY_RUN" = 1 ]; then
    echo "run   $name: $(describe "$@")"
    return 0
  fi
  echo "== $name: $(describe "$@")"
  local t0 started status=done
  t0=$(date +%s); started=$(date -u +%FT%TZ)
  # A stop (SIGTERM, SIGINT, SIGHUP) still logs the attempt's time, as `interrupted`.
  trap 'log_attempt "$name" interrupted "$t0" "$started"; exit 143' TERM INT HUP
  "$@" || status=failed
  trap - TERM INT HUP
  log_attempt "$name" "$status" "$t0" "$started"
  if [ "$status" != done ]; then
    echo "step $name failed; fix the cause and rerun $0 (finished steps are skipped)" >&2
    exit 1
  fi
  date -u +%FT%TZ > "$m"
}

# config_str CONFIG KEY: the first string value of KEY in the TOML file CONFIG (empty when none).
config_str() { sed -n "s/^$2 *= *\"\([^\"]*\)\".*/\1/p" "$1" | head -n1; }

# train_out CONFIG: its train.out.
train_out() { config_str "$1" out; }

# train_args CONFIG [SEED] [SET...]: sets TRAIN_ARGS to the train arguments of the config's run, or (with
# SEED) of that training seed's run: train.seed=SEED into <train.out>_s<SEED>; --resume once the
# run has a `last`. SET... (e.g. headline.sh's DATA=lt data root, the APA augmented set) are
# added as given, and train.out moves under $RUNS.
train_args() {
  local cfg=$1 seed=${2:-} base out
  shift 2 || shift $#
  base=$(train_out "$cfg")
  [ -n "$base" ] || { echo "$cfg: no train.out" >&2; return 1; }
  TRAIN_ARGS=(train --config "$cfg")
  TRAIN_ARGS+=("$@")
  out=$base
  if [ "${RUNS:-runs}" != runs ]; then out=${RUNS:-runs}/${out#runs/}; fi
  if [ -n "$seed" ]; then
    out=${out}_s$seed
    TRAIN_ARGS+=(--set "train.seed=$seed")
  fi
  if [ "$out" != "$base" ]; then TRAIN_ARGS+=(--set "train.out=$out"); fi
  if [ -f "$out/last" ]; then TRAIN_ARGS+=(--resume); fi
}

# train_run CONFIG [SEED]: a fresh run, or --resume when its train.out already has a checkpoint.
train_run() {
  train_args "$@" || return 1
  "$VLA" "${TRAIN_ARGS[@]}"
}

# describe CMD...: the command as it will run (train_run resolved to fresh or --resume).
describe() {
  if [ "$1" = train_run ]; then
    shift
    train_args "$@" || return 1
    echo "$VLA ${TRAIN_ARGS[*]}"
  else
    echo "$*"
  fi
}
