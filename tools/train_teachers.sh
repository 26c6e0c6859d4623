#!/usr/bin/env bash
# Train the three teachers in sequence, each from the previous teacher's successful terminal
# states (the handoff buffers), and store them in OUT (default models/).
#   tools/train_teachers.sh [OUT] [PROFILE] [SEED]
set -euo pipefail
OUT=${1:-models}
PROFILE=${2:-quick}
SEED=${3:-0}
CALM=${CALM:-target/release/calm}
RUNS=runs/teachers-$PROFILE-$SEED
mkdir -p "$RUNS" "$OUT"
prev=""
for stage in reposition grasp lift; do
  dir=$RUNS/teacher-$stage
  resets=()
  [ -n "$prev" ] && resets=(--resets "$RUNS/handoff-$prev.json")
  start=$(date +%s)
  "$CALM" train-teacher --stage $stage --profile "$PROFILE" --seed "$SEED" --out "$dir" "${resets[@]}" --json > "$RUNS/train-$stage.json"
  echo "$stage: trained in $(( $(date +%s) - start )) s"
  # The next stage starts from this teacher's successful terminal states (1,000 episodes, seed 1).
  if [ "$stage" != lift ]; then
    "$CALM" eval-teacher --stage $stage --policy "$dir" --profile "$PROFILE" --episodes 1000 --seed 1 "${resets[@]}" --save-handoff "$RUNS/handoff-$stage.json" --json > "$RUNS/handoff-eval-$stage.json"
  fi
  rm -rf "$OUT/teacher-$stage"
  mkdir -p "$OUT/teacher-$stage"
  for f in policy.bpk state.json metrics.json metrics.jsonl learning_curve.png success_map.png bc.json config.toml selection.json resets.json; do
    [ -e "$dir/$f" ] && cp "$dir/$f" "$OUT/teacher-$stage/"
  done
  echo "tools/train_teachers.sh $OUT $PROFILE $SEED  (stage $stage: calm train-teacher --stage $stage --profile $PROFILE --seed $SEED ${resets[*]})" > "$OUT/teacher-$stage/command.txt"
  prev=$stage
done
