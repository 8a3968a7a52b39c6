#!/usr/bin/env bash
# The weak-versus-full table on the real off-road frames (docs/results.md):
# convert the SemanticKITTI-layout sequences, train on 01-03, evaluate on 04-07
# through `lidarflow run pipelines/replay.toml` and `lidarflow eval`.
#
#   tools/offroad_table.sh [DATA=../shared/data/offroad] [OUT=out/offroad]
#
# Environment: LIDARFLOW (the binary, default `lidarflow`), EPOCHS (default 10),
# RUNS (which trainings, default the table of docs/results.md: full full-seed2
# w20 w20-seed2 w50 w100 w200 no-merge no-aug no-rec no-cls no-clus no-wsl;
# NAME-seedN trains NAME with seed N; fgnet-full and fgnet-w20 are full and w20 with the
# `fgnet` point backbone).
# Each model's training log is OUT/NAME.log.
set -euo pipefail
data=${1:-../shared/data/offroad}
out=${2:-out/offroad}
bin=${LIDARFLOW:-lidarflow}
epochs=${EPOCHS:-10}
runs=${RUNS:-full full-seed2 w20 w20-seed2 w50 w100 w200 no-merge no-aug no-rec no-cls no-clus no-wsl}
base=models/configs/offroad.json
mkdir -p "$out/logs" "$out/models" "$out/configs"

# One log per sequence, 20 weak labels per frame sampled from the truth (seed 0).
[ -f "$out/logs/off-07.mcap" ] || "$bin" convert kitti "$data" --out "$out/logs/off.mcap"
train=("$out"/logs/off-0{1,2,3}.mcap)
held_out=("$out"/logs/off-0{4,5,6,7}.mcap)

# The sensor's view overlaid with one switch, as a config file of its own.
config() {
  python3 - "$base" "$2" > "$out/configs/$1.json" <<'PY'
import json, sys
config = json.load(open(sys.argv[1]))
config.update(json.loads(sys.argv[2]))
print(json.dumps(config, indent=2))
PY
  echo "$out/configs/$1.json"
}

for run in $runs; do
  args=()
  # NAME-seedN: the run NAME with another seed of weights, order and augmentation.
  seed=1
  if [[ $run == *-seed* ]]; then seed=${run##*-seed}; fi
  kind=${run%-seed*}
  case $kind in
    full) args=(--full --config "$(config "$run" '{}')") ;;
    w20) args=(--config "$(config "$run" '{}')") ;;
    fgnet-full) args=(--full --config "$(config "$run" '{"backbone": "fgnet"}')") ;;
    fgnet-w20) args=(--config "$(config "$run" '{"backbone": "fgnet"}')") ;;
    w50|w100|w200) args=(--labels "${kind#w}" --config "$(config "$run" '{}')") ;;
    no-merge) args=(--config "$(config "$run" '{"merge": false}')") ;;
    no-*) args=(--config "$(config "$run" "{\"weights\": {\"${kind#no-}\": 0.0}}")") ;;
    *) echo "unknown run $run" >&2; exit 2 ;;
  esac
  if [ ! -f "$out/models/$run/model.bpk" ]; then
    "$bin" train --data "${train[@]}" --out "$out/models/$run" --epochs "$epochs" --seed "$seed" "${args[@]}" \
      > "$out/$run.log" 2>&1
  fi
  tail -n 1 "$out/$run.log"
done

models=()
for run in $runs; do models+=("$out/models/$run"); done
python3 tools/segment_table.py --binary "$bin" --models "${models[@]}" --logs "${held_out[@]}" \
  --work "$out/table" | tee "$out/table.md"
