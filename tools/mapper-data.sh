#!/usr/bin/env bash
# The mapper's recordings (docs/MAPPER.md): the training set (random-waypoint seeds 11-16 and
# task seeds 21-23, 10 minutes each, plus runs/paired-default.mcap, seed 7, if present) under
# runs/mapper-data/ and the test set (random seeds 9001-9003, task seed 9101) under
# runs/mapper-test/, all on the ur7e-default twin. Recordings that exist are kept.
# With --more also a second 90 minutes of training data under runs/mapper-data2/ (random seeds
# 17-22, task seeds 24-26; docs/MAPPER.md, "Patch tokens").
# With --confirm also a second test set under runs/mapper-test2/ (random seeds 9004-9006, task
# seed 9102), recorded on 2026-12-25 after the first one had been looked at (docs/MAPPER.md,
# "A confirmation test set").
# With --final also a third test set under runs/mapper-test3/ (random seeds 9007-9009, task
# seed 9103), recorded on 2026-12-25 after the first two had been read for several GRUs, for the
# number claimed (docs/MAPPER.md, "Per-joint loss weights and a third test set").
# With --fourth also a fourth test set under runs/mapper-test4/ (random seeds 9010-9012, task
# seed 9104), recorded on 2026-12-25 after the third had been read for the per-joint loss
# weights, for the load channels' claim (docs/MAPPER.md, "Load channels").
# Usage: bash tools/mapper-data.sh [--more] [--confirm] [--final] [--fourth] [CALM_BINARY]   (about 2 minutes on 2 cores; needs git history)
set -euo pipefail
cd "$(dirname "$0")/.."
more=0
confirm=0
final=0
fourth=0
fifth=0
while [ $# -gt 0 ]; do
  case "$1" in
    --more) more=1; shift ;;
    --confirm) confirm=1; shift ;;
    --final) final=1; shift ;;
    --fourth) fourth=1; shift ;;
    --fifth) fifth=1; shift ;;
    *) break ;;
  esac
done
calm=${1:-target/release/calm}
fx=configs/effects/ur7e-default.toml
mkdir -p runs/mapper-data runs/mapper-test
# The task recordings replay routed episodes of teachers pinned by commit (the teachers of
# 9fb726a, both boxes), so that retraining models/teacher-* does not move the test set.
pin=9fb726a
teachers=runs/mapper-teachers-$pin
if [ ! -f "$teachers/models/teacher-lift/policy.bpk" ]; then
  if ! git cat-file -e "$pin^{commit}" 2>/dev/null; then
    echo "mapper-data: commit $pin (the pinned task teachers) is not in this clone; fetch the full history (git fetch --unshallow)" >&2
    exit 1
  fi
  mkdir -p "$teachers"
  git archive "$pin" models/teacher-reposition models/teacher-grasp models/teacher-lift | tar -x -C "$teachers"
fi
record() { # dir excitation seed
  local out="runs/$1/$2-$3.mcap"
  [ -f "$out" ] && return 0
  local extra=()
  [ "$2" = task ] && extra=(--teachers "$teachers/models/teacher-reposition" "$teachers/models/teacher-grasp" "$teachers/models/teacher-lift")
  "$calm" collect-current --effects "$fx" --minutes 10 --seed "$3" --excitation "$2" \
    "${extra[@]}" --out "$out" --json > "runs/$1/$2-$3.json"
}
for s in 11 12 13 14 15 16; do record mapper-data random "$s"; done
for s in 21 22 23; do record mapper-data task "$s"; done
if [ "$more" = 1 ]; then
  mkdir -p runs/mapper-data2
  for s in 17 18 19 20 21 22; do record mapper-data2 random "$s"; done
  for s in 24 25 26; do record mapper-data2 task "$s"; done
fi
testset() { # dir task-seed random-seeds...: records what is missing, then lists the set
  local dir=$1 task=$2
  shift 2
  mkdir -p "runs/$dir"
  for s in "$@"; do record "$dir" random "$s"; done
  record "$dir" task "$task"
  ls "runs/$dir"/*.mcap
}
testset mapper-test 9101 9001 9002 9003
[ "$confirm" = 0 ] || testset mapper-test2 9102 9004 9005 9006
[ "$final" = 0 ] || testset mapper-test3 9103 9007 9008 9009
[ "$fourth" = 0 ] || testset mapper-test4 9104 9010 9011 9012
[ "$fifth" = 0 ] || testset mapper-test5 9105 9013 9014 9015
ls runs/mapper-data/*.mcap
[ "$more" = 0 ] || ls runs/mapper-data2/*.mcap
