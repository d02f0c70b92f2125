#!/usr/bin/env bash
# Sets everything up, builds, and runs the main job.
# (Until dslo_run lands this runs the kernel micro-benchmark.)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install_deps.sh"
bash "$root/scripts/build.sh"
"$root/build/bench/dslo_kernel_bench"
