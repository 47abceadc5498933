#!/usr/bin/env bash
# Build the C++ core into the source tree (odt_cli/engine/_core*.so), for
# developing with PYTHONPATH=. instead of reinstalling: `tools/build_inplace.sh`.
# PYTHON picks the interpreter (default: .venv/bin/python, else python3).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}"
cmake -S . -B build/inplace -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DPython_EXECUTABLE="$(command -v "$PY" || echo "$PY")" >/dev/null
cmake --build build/inplace
cmake --install build/inplace --prefix . >/dev/null
