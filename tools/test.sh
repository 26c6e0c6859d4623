#!/usr/bin/env bash
# The project's test command (README). One build profile (dev, dependencies optimised) for
# everything, so CI compiles once.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --locked --all-targets
