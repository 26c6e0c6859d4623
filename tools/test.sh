#!/usr/bin/env bash
# The project's test command (README): formatting, lints, then every test target. One build
# profile (dev, dependencies optimised) for the tests, so CI compiles them once; clippy's check
# build comes first and stops a run that would fail anyway. Ends with one summary line over all
# test binaries. Extra arguments go to the test binaries, e.g. `bash tools/test.sh --skip slow_`
# skips the convergence and end-to-end tests (CI runs them all).
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --check

echo "== cargo clippy --all-targets -- -D warnings"
cargo clippy --locked --all-targets -- -D warnings

echo "== cargo test"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
set +e
if [ "$#" -gt 0 ]; then
  cargo test --locked --no-fail-fast --all-targets -- "$@" 2>&1 | tee "$log"
else
  cargo test --locked --no-fail-fast --all-targets 2>&1 | tee "$log"
fi
rc=${PIPESTATUS[0]}
set -e
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($i ~ /^passed;?$/) p += $(i-1); if ($i ~ /^failed;?$/) f += $(i-1) } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$log"
exit "$rc"
