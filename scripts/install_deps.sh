#!/usr/bin/env bash
# Installs every system and Python dependency of libdslo. Idempotent: a second run only checks.
#   System: Debian packages (needs root, or sudo).  Python: a virtual environment in .venv.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

# The core library needs Eigen, OpenMP (GCC's libgomp) and nlohmann-json; libxsmm (static archives,
# linked into libdslo.so) is its matrix product where found (DSLO_WITH_LIBXSMM; Eigen's without);
# Catch2 the tests; PCL only the optional PCL adapter (dslo_pcl), dslo_run's .pcd/.ply input and
# their tests; clang and its runtimes (libFuzzer, the sanitizers) the fuzz targets (scripts/fuzz.sh,
# the fuzz.smoke test); tcmalloc the trainer's heap allocator (scripts/train_default_model.sh
# preloads it: glibc's returns the large activations' pages to the kernel every step).
apt_packages=(build-essential cmake ninja-build pkg-config libeigen3-dev libomp-dev nlohmann-json3-dev
              libxsmm-dev catch2 libpcl-dev python3-venv clang libclang-rt-14-dev
              libtcmalloc-minimal4)
missing=()
for p in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  sudo=""; [[ $(id -u) -eq 0 ]] || sudo="sudo"
  echo "[deps] installing Debian packages: ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

venv="$root/.venv"
if [[ ! -x "$venv/bin/python" ]]; then
  echo "[deps] creating the Python virtual environment $venv"
  python3 -m venv "$venv"
fi
# The Python packages (python/: dslo_ref, dslo_sim, dslo_train) are installed editable with their
# dependencies from python/pyproject.toml (scripts/requirements.txt lists the same ones). The
# stamp covers the package's folder and its pyproject, so a venv installed from the package's old
# folder (under tools/) or with other requirements reinstalls.
pkg=python
stamp="$venv/.dslo-requirements"
want=$({ echo "$pkg"; cat "$root/$pkg/pyproject.toml"; } | sha256sum | cut -d' ' -f1)
if [[ ! -f "$stamp" || "$(cat "$stamp")" != "$want" ]]; then
  # PyTorch's wheels and the CUDA libraries they bring take ~5.6 GB installed. pip's cache would
  # keep a second copy of the downloads, so it is off; a full disk fails here, by name, instead
  # of halfway through pip with an OSError.
  need_gb=7
  for dir in "$venv" "${TMPDIR:-/tmp}"; do
    free_gb=$(( $(df -Pk "$dir" | awk 'NR==2 {print $4}') / 1048576 ))
    if (( free_gb < need_gb )); then
      echo "[deps] error: $free_gb GB free on the file system of $dir; the Python packages need about $need_gb GB" >&2
      exit 1
    fi
  done
  echo "[deps] installing Python packages into $venv (PyTorch is large: a few minutes)"
  export PIP_NO_CACHE_DIR=1
  "$venv/bin/python" -m pip install -q --upgrade pip
  "$venv/bin/python" -m pip install -q -e "$root/$pkg[all]"
  echo "$want" > "$stamp"
fi
# The build tools of the Python bindings (bindings/python/pyproject.toml, [build-system] requires:
# tests/python/test_bindings.py checks that the two agree). The bindings themselves need the C++
# build: scripts/install_bindings.sh builds and installs them (scripts/test.sh runs it).
bindings_build=("scikit-build-core>=0.10" "nanobind>=2.0")
PIP_NO_CACHE_DIR=1 "$venv/bin/python" -m pip install -q "${bindings_build[@]}"
echo "[deps] ok"
