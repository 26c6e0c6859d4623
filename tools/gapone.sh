#!/usr/bin/env bash
# Scratch helper (not CI): record one gap-bench scenario as the bench does (scenario i of the
# sorted folder gets seed S + i) and diagnose it. Usage: tools/gapone.sh NAME SEED [OUT]
set -euo pipefail
name=$1; seed=$2; out=${3:-runs/gb/one}
mkdir -p "$out"
files=($(ls configs/gap-scenarios/*.toml | sort))
for i in "${!files[@]}"; do
  [ "$(basename "${files[$i]}" .toml)" = "$name" ] && idx=$i
done
s=$((seed + idx))
calm=target/release/calm
$calm collect-current --hardware twin --effects "configs/gap-scenarios/$name.toml" --minutes 4 \
  --seed $s --out "$out/$name-$seed.mcap" --json > /dev/null
$calm gap diagnose --data "$out/$name-$seed.mcap" --json > "$out/$name-$seed.json"
