#!/usr/bin/env bash
# Train and evaluate the four mappers on one paired recording (the numbers in README.md /
# docs/MAPPER.md come from this script).
#   tools/train_mappers.sh DATA.mcap OUTDIR [PROFILE] [SEED]
set -euo pipefail
data=$1; out=$2; profile=${3:-quick}; seed=${4:-0}
calm=${CALM:-target/release/calm}
mkdir -p "$out"
for m in linear mlp gru transformer; do
  "$calm" train-mapper --data "$data" --model $m --profile "$profile" --seed "$seed" --out "$out/$m" --json > "$out/$m.train.json"
done
"$calm" eval-mapper --data "$data" --models "$out/linear" "$out/mlp" "$out/gru" "$out/transformer" --plot "$out" --json > "$out/eval.json"
python3 - "$out/eval.json" <<'PY'
import json, sys
v = json.load(open(sys.argv[1]))
lin = v["models"]["linear"]["mae"]
for name, m in v["models"].items():
    print(f"{name:12s} MAE {m['mae']:.4f} A  RMSE {m['rmse']:.4f} A  horizon MAE {m['horizon_mae']:.4f} A  ({m['mae']/lin:.2f} x linear)")
PY
