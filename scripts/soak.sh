#!/usr/bin/env bash
# The soak of issue 10: 10 000 frames (by default) through one dslo::Odometry stream with the
# default model, on the synthetic sequence traversed forward and back; prints the RSS after the
# warm-up and at the end, the latency of the first and last 1000 frames and its trend, and the
# frames by status (tests/robustness/soak.cpp). Builds build/ first (scripts/build.sh).
#   bash scripts/soak.sh [dslo_soak options: --frames N --threads T --columns C --weights F ...]
# A quiet machine gives a meaningful latency trend; OMP_WAIT_POLICY=passive keeps a 2-thread
# stream from spinning against other processes (README).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/build.sh" >/dev/null
echo "[soak] load average: $(cut -d' ' -f1-3 /proc/loadavg)"
OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive} "$root/build/tests/robustness/dslo_soak" --check "$@"
echo "[soak] load average: $(cut -d' ' -f1-3 /proc/loadavg)"
