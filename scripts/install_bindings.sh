#!/usr/bin/env bash
# Builds the Python bindings (bindings/python: `import dslo`) and installs them into .venv, with
# pip and scikit-build-core, from the repository's CMake project (DSLO_PYTHON=ON). The build is
# kept in build-python/, so a second run rebuilds only what changed; it uses .venv's nanobind and
# scikit-build-core (scripts/install_deps.sh installs them) instead of an isolated build
# environment, whose path would change from run to run and invalidate the kept build.
#   scripts/install_bindings.sh [extra pip options, e.g. -C cmake.define.DSLO_NATIVE=OFF]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
python=$root/.venv/bin/python
[[ -x $python ]] || { echo "[bindings] no $root/.venv: run scripts/install_deps.sh first" >&2; exit 1; }
export CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL:-$(nproc)}
echo "[bindings] building and installing bindings/python into .venv (build folder build-python/)"
"$python" -m pip install -q --no-build-isolation --no-deps -C build-dir="$root/build-python" "$@" \
  "$root/bindings/python"
(cd / && "$python" -c "import dslo; print('[bindings] dslo', dslo.__version__, 'from', dslo.__file__)")
