#!/usr/bin/env bash
# Installs what a fresh Debian machine lacks to build tether, and nothing twice:
# OpenCV (the pickup detector) and clang (the opencv crate generates its bindings with it).
set -euo pipefail
need=()
for pkg in libopencv-dev clang libclang-dev; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "installing: ${need[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
command -v cargo >/dev/null || { echo "cargo not found: install the Rust toolchain (rustup) first" >&2; exit 1; }
