#!/usr/bin/env bash
# Sets everything up, builds, and runs the main job: dslo_run with the default model on a sample
# sequence (the first frames of KITTI 07's real trajectory, simulated; see python/dslo_sim).
#   scripts/run_main.sh [FRAMES]      (default 250 frames, about 160 m: enough for the 100 m segments)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
frames=${1:-250}
bash "$root/scripts/install_deps.sh"
bash "$root/scripts/build.sh"
py="$root/.venv/bin/python"
kitti="$root/../shared/kitti"

# The sample sequence, generated once (deterministic for a seed).
seq="$root/data/sample/07_f$frames"
if [[ ! -f "$seq/.complete" ]]; then
  rm -rf "$seq"
  if [[ -f "$kitti/poses/07.txt" ]]; then
    echo "[main] simulating $frames frames along KITTI 07's real trajectory into $seq"
    "$py" -m dslo_sim "$kitti/poses/07.txt" "$kitti/sequences/07/calib.txt" "$seq" --frames "0:$frames" --seed 0
  else
    echo "[main] no KITTI trajectories beside the checkout: a synthetic sequence instead"
    "$root/build/tools/dslo_synth" "$seq" --frames "$frames"
  fi
  touch "$seq/.complete"
fi

# The shipped default model, or (until one is shipped) a seeded untrained one, said loudly.
weights=(--weights "$root/models/dslo_default.safetensors")
if [[ ! -f "$root/models/dslo_default.safetensors" ]]; then
  untrained="$root/data/untrained_seed7.safetensors"
  [[ -f "$untrained" ]] || "$py" -m dslo_ref.export --random --seed 7 --config full "$untrained" >/dev/null
  echo "[main] NOTE: no trained model is shipped yet: using an UNTRAINED seeded model ($untrained);"
  echo "[main]       its poses are noise, this run only shows the pipeline end to end."
  weights=(--weights "$untrained")
fi
# OpenMP threads that spin at barriers lose badly when another process holds a core (measured on
# this 2-core machine with one core busy: 458 ms -> 97 ms a frame); sleeping costs little here.
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
# dslo_run refines after the network (docs/refinement.md); the simulated scans are instantaneous,
# so they are not de-skewed.
"$root/build/tools/dslo_run" "$seq" "${weights[@]}" --no-deskew --out "$root/data/sample/07_f${frames}_est.txt"
