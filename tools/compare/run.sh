#!/usr/bin/env bash
# calm's benchmarks beside MuJoCo and PyTorch references, as ratios, in one sitting
# (docs/SPEED.md). Not run by CI. Sets up a Python environment of its own under target/ the
# first time (MuJoCo and the PyTorch wheel, a few GB), builds the release binary if needed.
#   tools/compare/run.sh [--rounds N] [--only sim] ...   (arguments go to run.py)
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=target/compare-venv
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import mujoco, torch" 2>/dev/null; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r tools/compare/requirements.txt
fi
cargo build --release --quiet
exec "$VENV/bin/python" tools/compare/run.py --python "$VENV/bin/python" "$@"
