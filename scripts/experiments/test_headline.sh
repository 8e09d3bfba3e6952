#!/usr/bin/env bash
# Tests headline.sh, the wrapper that maps its environment onto `vla campaign run`, without the
# simulator or training, in seconds: with a fake `vla`, the exact campaign file and `--set`
# overrides each choice gives (DATA, FULL_RUN, STATE, EPISODES, SEEDS, TRAIN_SEEDS, FULL_REF,
# FROM_RECORDS, DRY_RUN), and the refusals (an unknown DATA, a missing FULL_REF or FROM_RECORDS
# directory); with the real `vla`, the dry-runs of what it asks for: the campaign files and
# overrides are accepted, FROM_RECORDS's runs show as restored from their records while FULL is
# still to run, TRAIN_SEEDS's runs and EPISODES reach the plan, and a dry-run writes nothing.
source "$(dirname "$0")/test_steps_lib.sh"
H=$here/headline.sh
want() { [ "$1" = "$2" ] || fail "expected: $2
got:      $1"; }

# 1. The campaign of each DATA / FULL_RUN, with the FULL reference for the LT-count runs.
want "$(calls "$H")" "campaign run configs/campaign/headline.toml"
want "$(calls DRY_RUN=1 "$H")" "campaign run configs/campaign/headline.toml --dry-run"
DATA=lt VLA=$FAKE "$H" > /dev/null 2>&1 && fail "DATA=lt without the FULL reference must be refused"
mkdir -p "$repo/models/core-full" && echo '{}' > "$repo/models/core-full/eval.json"
want "$(calls DATA=lt "$H")" "campaign run configs/campaign/ltdata.toml --set compare.lt.reference=models/core-full/eval.json --set report.extra=[\"full=models/core-full/eval.json\"]"
want "$(calls DATA=lt FULL_RUN=1 FULL_REF=models/core-full/eval.json "$H")" \
  "campaign run configs/campaign/ltdata_full.toml --set compare.full_ref.reference=models/core-full/eval.json --set report.extra=[\"full_ref=models/core-full/eval.json\"]"
DATA=lt FULL_REF=elsewhere/none.json VLA=$FAKE "$H" > /dev/null 2>&1 && fail "a missing FULL_REF must be refused"
DATA=nope VLA=$FAKE "$H" > /dev/null 2>&1 && fail "an unknown DATA must be refused"

# 2. State, evaluation protocol and training seeds.
want "$(calls STATE=runs/x EPISODES=30 SEEDS=0,1,2 TRAIN_SEEDS="1 2" "$H")" \
  "campaign run configs/campaign/headline.toml --set campaign.state=runs/x --set evaluation.core.episodes=30 --set evaluation.core.seeds=\"0,1,2\" --set campaign.seeds=[0, 1, 2]"

# 3. FROM_RECORDS: each run with a committed evaluation there is restored from it, the others not.
rec=$repo/records && mkdir -p "$rec/lt" "$rec/apa" && echo '{"lt":1}' > "$rec/lt/eval.json" && echo '{"apa":1}' > "$rec/apa/eval.json"
for st in datagen:lt train:lt select:lt eval:lt; do
  printf '{"step":"%s","status":"done","wall_s":60,"started":"a","finished":"b"}\n' "$st" >> "$rec/timings.jsonl"
done
c=$(calls DATA=lt FULL_RUN=1 FROM_RECORDS=records "$H")
want "${c#*report.extra=\[\"full_ref=models/core-full/eval.json\"\] }" \
  "--set condition.lt.from_records=records --set condition.apa.from_records=records"
want "$(calls FROM_RECORDS=records DRY_RUN=1 "$H")" \
  "campaign run configs/campaign/headline.toml --set condition.lt.from_records=records --set condition.apa.from_records=records --dry-run"
FROM_RECORDS=nowhere VLA=$FAKE "$H" > /dev/null 2>&1 && fail "a missing FROM_RECORDS directory must be refused"

# 4. The real vla's dry-runs of what the wrapper asks for.
out=$(DATA=lt FULL_RUN=1 FROM_RECORDS=records DRY_RUN=1 VLA=$REAL "$H" 2>&1) || { echo "$out"; fail "the FROM_RECORDS dry-run failed"; }
for st in datagen:lt train:lt select:lt eval:lt augment:apa train:apa select:apa eval:apa; do
  echo "$out" | grep -q "^done   $st " || fail "FROM_RECORDS: $st is not shown done: $out"
done
[ "$(echo "$out" | grep -c '(restored from records)$')" -eq 8 ] || fail "FROM_RECORDS: expected 8 restored steps: $out"
for st in datagen:full train:full eval:full compare:apa compare:lt compare:full_ref; do
  echo "$out" | grep -q "^run    $st " || fail "FROM_RECORDS: $st is not to run: $out"
done
echo "$out" | grep -q '^run    compare:lt .* --reference runs/ltdata/full/eval ' || fail "compare:lt is not against this FULL run: $out"
echo "$out" | grep -q '^always report .*--run full=runs/ltdata/full/eval --run full_ref=models/core-full/eval.json --run lt=runs/ltdata/lt/eval --run apa=runs/ltdata/apa/eval ' \
  || fail "the report: $(echo "$out" | grep report)"
[ -e "$repo/runs" ] && fail "a dry-run wrote into runs/"
rm "$rec/apa/eval.json"
out=$(DATA=lt FROM_RECORDS=records DRY_RUN=1 VLA=$REAL "$H" 2>&1) || fail "a dry-run restoring LT only failed: $out"
echo "$out" | grep -q '^done   train:lt ' && echo "$out" | grep -q '^run    train:apa ' || fail "LT only: $out"
echo "$out" | grep -q '^run    datagen:lt ' || fail "the datagen APA still needs is not to run: $out"
out=$(TRAIN_SEEDS=1 EPISODES=30 DRY_RUN=1 VLA=$REAL "$H" 2>&1) || { echo "$out"; fail "the TRAIN_SEEDS dry-run failed"; }
echo "$out" | grep -q '^run    train:apa_s1 .*--set train.seed=1 --set train.out=runs/apa_s1$' || fail "TRAIN_SEEDS: $out"
echo "$out" | grep -q '^run    eval:lt .*--episodes 30 --seeds 0 ' || fail "EPISODES: $(echo "$out" | grep 'eval:lt ')"
echo "headline.sh -> vla campaign run: ok"
