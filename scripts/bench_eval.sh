#!/usr/bin/env bash
# Closed-loop evaluation and data generation speed, all cases on the same task, the
# same official init states, the same step limit and 2 worker processes each, interleaved per
# round so they see the same machine load; figures are medians over the rounds:
#   (a)  the plain-Python LIBERO loop as OpenVLA's run_libero_eval.py writes it
#        (scripts/bench/libero_peer.py, zero action, 2 processes), as written (its default
#        render) and (a=) with the bridge's fast render, i.e. the pixels `vla eval --fast-render` draws;
#   (b)  `vla eval --policy zero`;
#   (c)  `vla eval` with a trained checkpoint (skipped, saying so, without one);
#   (d)  `vla datagen` demos/h;
#   (b), (c) and (d) each with the default control loop (`--sim-loop rust`) and with
#   robosuite's own (`--sim-loop python`, the "py loop" lines).
# Steps/s = policy steps (settle steps not counted) / wall time of the whole command (process
# start, LIBERO import, scene construction and resets included), for every case alike.
# With --before BIN (e.g. a build of main), (b)-(d) also run with that binary, and the datagen
# frames of both binaries are compared pixel for pixel.
# Last lines: the Rust loop against robosuite's for the zero policy and the checkpoint, then
# `vla/python env steps/s ratio, same pixels (c vs a=): X` and `vla/python env steps/s ratio: X`
# = (c) / (a), the trained checkpoint (default loop) against the peer as written.
# Usage: scripts/bench_eval.sh [--checkpoint DIR] [--before BIN] [--task core:1] [--episodes 4]
#        [--max-steps 120] [--rounds 1] [--demos 2]
set -euo pipefail
cd "$(dirname "$0")/.."
VLA=${VLA:-target/release/vla}
VENV=${VLA_VENV:-$PWD/.venv}
PY=$VENV/bin/python
CKPT=""; BEFORE=""; TASK=core:1; EPISODES=4; MAX_STEPS=120; ROUNDS=1; DEMOS=2
while [ $# -gt 0 ]; do
  case "$1" in
    --checkpoint) CKPT="$2"; shift ;;
    --before) BEFORE="$2"; shift ;;
    --task) TASK="$2"; shift ;;
    --episodes) EPISODES="$2"; shift ;;
    --max-steps) MAX_STEPS="$2"; shift ;;
    --rounds) ROUNDS="$2"; shift ;;
    --demos) DEMOS="$2"; shift ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done
[ -x "$VLA" ] || { echo "$VLA is missing: run scripts/setup.sh (or set VLA=path/to/vla)" >&2; exit 1; }
[ -x "$PY" ] || { echo "$PY is missing: run scripts/setup.sh (or set VLA_VENV)" >&2; exit 1; }
export VLA_VENV=$VENV
if [ -n "$CKPT" ] && [ ! -e "$CKPT" ]; then echo "checkpoint $CKPT does not exist" >&2; exit 1; fi
[ -z "$CKPT" ] && echo "(c) skipped: no --checkpoint given (train one, e.g. train --config configs/lt.toml, then pass --checkpoint runs/lt)"
TMP=$(mktemp -d /tmp/bench_eval.XXXXXX)
trap 'rm -rf "$TMP"' EXIT
now() { date +%s.%N; }
steps_of() { "$PY" -c "import json,sys; print(sum(json.loads(l)['steps'] for l in open(sys.argv[1]) if l.strip()))" "$1/episodes.jsonl"; }
rate() { "$PY" -c "import sys; print(f'{float(sys.argv[1]) / (float(sys.argv[3]) - float(sys.argv[2])):.2f}')" "$@"; }
declare -A R  # case -> space-separated steps/s (or demos/h) per round

# The task's suite and LIBERO name, and the init states `vla eval` plays (episode e of seed 0).
"$VLA" eval --policy zero --tasks "$TASK" --episodes "$EPISODES" --seeds 0 --max-steps 1 --workers 1 --out "$TMP/probe" >"$TMP/probe.log" 2>&1 \
  || { cat "$TMP/probe.log" >&2; exit 1; }
read -r SUITE NAME < <("$PY" -c "import json,sys; r=json.loads(open(sys.argv[1]).readline()); print(r['task'].replace('/', ' ', 1))" "$TMP/probe/episodes.jsonl")
INITS=$("$PY" -c "import json,sys; r=sorted((json.loads(l) for l in open(sys.argv[1])), key=lambda r: r['episode']); print(','.join(str(x['init']) for x in r))" "$TMP/probe/episodes.jsonl")
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg); task $SUITE/$NAME; init states $INITS; max $MAX_STEPS steps; 2 workers; $ROUNDS round(s)"
echo "running beside: $(ps -eo pid,ni,pcpu,args --sort=-pcpu | awk 'NR>1 && $3>5 {printf "%s(ni %s, %s%%) ", substr($4,1,40), $2, $3}' | head -c 600)"

peer() {  # $1 = extra flag; 2 processes, init states split between them
  local a b t0 t1 s=0
  a=$(echo "$INITS" | tr ',' '\n' | awk 'NR%2==1' | paste -sd,)
  b=$(echo "$INITS" | tr ',' '\n' | awk 'NR%2==0' | paste -sd,)
  t0=$(now)
  "$PY" scripts/bench/libero_peer.py --suite "$SUITE" --task "$NAME" --inits "$a" --max-steps "$MAX_STEPS" $1 >"$TMP/p0" 2>/dev/null &
  "$PY" scripts/bench/libero_peer.py --suite "$SUITE" --task "$NAME" --inits "$b" --max-steps "$MAX_STEPS" $1 >"$TMP/p1" 2>/dev/null &
  wait
  t1=$(now)
  for f in "$TMP/p0" "$TMP/p1"; do s=$((s + $(sed -n 's/^peer: \([0-9]*\) policy steps.*/\1/p' "$f"))); done
  rate "$s" "$t0" "$t1"
}
vla_eval() {  # $1 = binary, $2 = out, rest = policy args
  local bin=$1 out=$2 t0 t1; shift 2
  t0=$(now)
  "$bin" eval "$@" --tasks "$TASK" --episodes "$EPISODES" --seeds 0 --max-steps "$MAX_STEPS" --workers 2 --out "$out" >"$out.log" 2>&1
  t1=$(now)
  sed -n 's/^this run: .*inference \([0-9.]*\) ms\/step.*environment \([0-9.]*\) ms\/step.*/policy \1 ms\/step, env \2 ms\/step per worker/p' "$out.log" >&2
  rate "$(steps_of "$out")" "$t0" "$t1"
}
datagen() {  # $1 = binary, $2 = out
  local bin=$1 out=$2; shift 2
  "$bin" datagen --tasks "$TASK" --counts "$DEMOS" --workers 2 --fast-render --seed 5 --out "$out" "$@" >"$out.log" 2>&1
  sed -n 's/.*(\([0-9.]*\) demos\/hour).*/\1/p' "$out.log"
}
add() { R[$1]="${R[$1]:-} $2"; printf '  %-34s %s\n' "$1" "$2"; }

for r in $(seq 1 "$ROUNDS"); do
  echo "round $r (load $(cut -d' ' -f1 /proc/loadavg))"
  add "(a) python peer, as written" "$(peer "")"
  add "(a=) python peer, fast render" "$(peer --same-render)"
  add "(b) vla eval zero" "$(vla_eval "$VLA" "$TMP/b$r" --policy zero --fast-render)"
  add "(b) py loop: vla eval zero" "$(vla_eval "$VLA" "$TMP/bp$r" --policy zero --fast-render --sim-loop python)"
  [ -n "$BEFORE" ] && add "(b) before: vla eval zero" "$(vla_eval "$BEFORE" "$TMP/B$r" --policy zero --fast-render)"
  if [ -n "$CKPT" ]; then
    add "(c) vla eval checkpoint" "$(vla_eval "$VLA" "$TMP/c$r" --checkpoint "$CKPT")"
    add "(c) py loop: vla eval checkpoint" "$(vla_eval "$VLA" "$TMP/cp$r" --checkpoint "$CKPT" --sim-loop python)"
    [ -n "$BEFORE" ] && add "(c) before: vla eval checkpoint" "$(vla_eval "$BEFORE" "$TMP/C$r" --checkpoint "$CKPT")"
  fi
  add "(d) vla datagen demos/h" "$(datagen "$VLA" "$TMP/d$r")"
  add "(d) py loop: vla datagen demos/h" "$(datagen "$VLA" "$TMP/dp$r" --sim-loop python)"
  if [ -n "$BEFORE" ]; then
    add "(d) before: vla datagen demos/h" "$(datagen "$BEFORE" "$TMP/D$r")"
    "$PY" - "$TMP/d$r" "$TMP/D$r" <<'EOF'
import glob, os, sys, h5py, numpy as np
(a,), (b,) = glob.glob(os.path.join(sys.argv[1], "*_demo.hdf5")), glob.glob(os.path.join(sys.argv[2], "*_demo.hdf5"))
with h5py.File(a) as fa, h5py.File(b) as fb:
    n = 0
    for d in fa["data"]:
        for k in ("agentview_rgb", "eye_in_hand_rgb"):
            x, y = fa[f"data/{d}/obs/{k}"][()], fb[f"data/{d}/obs/{k}"][()]
            assert x.shape == y.shape and np.array_equal(x, y), f"{d}/{k}: datagen frames differ from the --before binary's"
            n += x.shape[0]
print(f"  datagen frames identical to the --before binary's: {n} frames")
EOF
  fi
done

med() { "$PY" -c "import statistics,sys; v=[float(x) for x in sys.argv[1:]]; print(f'{statistics.median(v):.2f}' if v else 'n/a')" ${R[$1]:-}; }
echo "medians over $ROUNDS round(s):"
for k in "(a) python peer, as written" "(a=) python peer, fast render" "(b) vla eval zero" "(b) py loop: vla eval zero" \
         "(b) before: vla eval zero" "(c) vla eval checkpoint" "(c) py loop: vla eval checkpoint" \
         "(c) before: vla eval checkpoint" "(d) vla datagen demos/h" "(d) py loop: vla datagen demos/h" \
         "(d) before: vla datagen demos/h"; do
  [ -n "${R[$k]:-}" ] && printf '  %-34s %s\n' "$k" "$(med "$k")"
done
ratio() { "$PY" -c "import sys; print(f'{float(sys.argv[1]) / float(sys.argv[2]):.2f}')" "$1" "$2"; }
A=$(med "(a) python peer, as written"); AF=$(med "(a=) python peer, fast render")
echo "rust/python control loop, zero policy (b): $(ratio "$(med "(b) vla eval zero")" "$(med "(b) py loop: vla eval zero")")"
[ -n "$CKPT" ] && echo "rust/python control loop, checkpoint (c): $(ratio "$(med "(c) vla eval checkpoint")" "$(med "(c) py loop: vla eval checkpoint")")"
echo "rust/python control loop, datagen (d): $(ratio "$(med "(d) vla datagen demos/h")" "$(med "(d) py loop: vla datagen demos/h")")"
if [ -n "$CKPT" ]; then
  C=$(med "(c) vla eval checkpoint")
  echo "vla/python env steps/s ratio, same pixels (c vs a=): $(ratio "$C" "$AF")"
  echo "vla/python env steps/s ratio: $(ratio "$C" "$A")"
else
  echo "vla/python env steps/s ratio: n/a ((c) skipped: no --checkpoint)"
fi
