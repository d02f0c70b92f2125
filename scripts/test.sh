#!/usr/bin/env bash
# Sets everything up on a fresh machine, builds (warnings are errors), and runs every test suite:
# Catch2 through ctest, then pytest (after installing the Python bindings into .venv). Every suite
# runs even when an earlier one failed; the summary at the end names each failed suite, and the
# exit code is non-zero if any failed.
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install_deps.sh" || exit 1
bash "$root/scripts/build.sh" -DDSLO_WERROR=ON || { echo "[test] the build failed" >&2; exit 1; }

failed=()
echo "[test] C++ tests (ctest)"
(cd "$root/build" && ctest --output-on-failure -j "$(nproc)") || failed+=("C++ (ctest)")

# The Python bindings (bindings/python) into .venv; tests/python/test_bindings.py then requires
# them. If they do not build, that suite fails and the other Python tests still run (the bindings'
# tests skip).
echo "[test] Python bindings (scripts/install_bindings.sh)"
if bash "$root/scripts/install_bindings.sh" -C cmake.define.DSLO_WERROR=ON; then
  export DSLO_REQUIRE_BINDINGS=1
else
  failed+=("Python bindings (install)")
fi

echo "[test] Python tests (pytest)"
"$root/.venv/bin/python" -m pytest -q "$root/tests/python"
rc=$?
# pytest's 5 means "no test collected": a suite that ran nothing is a failure here too.
((rc == 0)) || failed+=("Python (pytest, exit $rc)")

if ((${#failed[@]})); then
  echo "[test] FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "[test] every suite passed"
