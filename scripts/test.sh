#!/usr/bin/env bash
# Sets everything up on a fresh machine, builds, and runs every test (Catch2 via ctest, then pytest).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install_deps.sh"
bash "$root/scripts/build.sh"
echo "[test] C++ tests"
(cd "$root/build" && ctest --output-on-failure -j "$(nproc)")
if [[ -d "$root/tests/python" ]]; then
  echo "[test] Python tests"
  "$root/.venv/bin/python" -m pytest -q "$root/tests/python"
fi
