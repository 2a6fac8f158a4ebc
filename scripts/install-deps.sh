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

# The Python side (training/, and the ONNX Runtime library the host loads from the onnxruntime
# wheel): installed from the pinned requirements when any of them is missing or mismatched.
PY="${TETHER_PYTHON:-python3}"
command -v "$PY" >/dev/null || { echo "$PY not found: install Python 3.10+ with pip" >&2; exit 1; }
if ! "$PY" - "$(dirname "$0")/../training/requirements.txt" <<'PYCHECK' >/dev/null 2>&1
import sys
from importlib.metadata import version
for line in open(sys.argv[1]):
    line = line.split("#")[0].strip()
    if not line:
        continue
    name, want = line.split("==")
    if version(name) != want:
        sys.exit(1)
PYCHECK
then
  echo "installing the Python requirements (training/requirements.txt)"
  "$PY" -m pip install -q -r "$(dirname "$0")/../training/requirements.txt"
fi
