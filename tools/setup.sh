#!/usr/bin/env bash
# Installs what a fresh Debian/Ubuntu machine lacks to build and run calm: fontconfig (plot text)
# and a font. With --tests also the Python packages the tests use (the `mcap` reader and SDU's
# `ur-rtde` client). Needs a Rust toolchain (rustup) already; uses sudo when not root.
set -euo pipefail

need=""
dpkg -s libfontconfig1-dev >/dev/null 2>&1 || need="$need libfontconfig1-dev"
dpkg -s fonts-dejavu-core >/dev/null 2>&1 || need="$need fonts-dejavu-core"
dpkg -s pkg-config >/dev/null 2>&1 || need="$need pkg-config"
if [ -n "$need" ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq $need
fi

if [ "${1:-}" = "--tests" ]; then
  python3 -m pip install --quiet --disable-pip-version-check "mcap>=1.1" "ur-rtde>=1.5" || {
    echo "pip install mcap ur-rtde failed" >&2; exit 1; }
fi
