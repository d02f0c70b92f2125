#!/usr/bin/env bash
# The accuracy table of README.md and models/MODEL_CARD.md: DSLO (the C++ engine, after a parity
# gate against the PyTorch reference; also with the paper's temporal relay on), KISS-ICP and the
# lagged-ground-truth floor on simulated KITTI 07-10, every frame of each sequence (7 964 frames,
# ~15 GB of scans in data/sim_full).
#   scripts/evaluate_default_model.sh                  simulate (once), run every method
#   WEIGHTS=x.safetensors scripts/evaluate_default_model.sh
#   REUSE=kiss_icp scripts/evaluate_default_model.sh   score KISS-ICP's earlier poses and timing again
#   METHODS=dslo,lagged_gt scripts/evaluate_default_model.sh   a subset (default: dslo, dslo_temporal,
#                                                        kiss_icp, lagged_gt; see dslo_train.evaluate)
#   METHODS=dslo,dslo_refine,cv_refine,kiss_icp,lagged_gt ...  the scan-to-map refinement
#                                                        (docs/refinement.md), with the network and alone
#   DROP=every2 (or gaps03) scripts/evaluate_default_model.sh   the frame-dropped sequences (every second
#                                                        frame; random gaps of 0-3 frames), into
#                                                        data/eval_full_DROP
#   THREADS=2 scripts/evaluate_default_model.sh          dslo_run and KISS-ICP at 2 threads (default 1)
#   DSLO_RUN=build-x/tools/dslo_run ...                  that dslo_run (default: the first built one,
#                                                        build/ first; a parity-gate failure stops)
#   REALISM=kitti scripts/evaluate_default_model.sh      on 07-10 simulated with dslo_sim --realism kitti
#                                                        (motion distortion, moving cars, ...; seed 0)
#                                                        in data/sim_kitti, results in data/eval_kitti
# Needs the build (scripts/build.sh) and ../shared/kitti. Takes ~20 min on 2 quiet cores, most of it
# KISS-ICP; the simulation takes ~7 min once.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
kitti="$root/../shared/kitti"
py=.venv/bin/python
export PYTHONPATH="$root/python" OMP_NUM_THREADS=1 OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
realism=${REALISM:-none}
if [[ $realism == none ]]; then
  sim=data/sim_full/sequences out=data/eval_full
else
  sim=data/sim_$realism/sequences out=data/eval_$realism
fi

# Re-simulated when incomplete, or of an earlier world version (realism.txt records it).
world=$($py -c 'from dslo_sim.simulate import WORLD_VERSION; print(WORLD_VERSION)')
for s in 07 08 09 10; do
  n=$(wc -l < "$kitti/poses/$s.txt")
  if [[ ! -f $sim/$s/poses.txt || $(ls "$sim/$s/velodyne" | wc -l) -ne $n ]] ||
    ! grep -qw "$world" "$sim/$s/realism.txt" 2>/dev/null; then
    $py -m dslo_sim "$kitti/poses/$s.txt" "$kitti/sequences/$s/calib.txt" "$sim/$s" --seed 0 --realism "$realism"
  fi
done
out=$out${DROP:+_$DROP}
mkdir -p "$out"
$py -m dslo_train.evaluate --root "$sim" --seqs 07,08,09,10 --out "$out" \
  --methods "${METHODS:-dslo,dslo_temporal,kiss_icp,lagged_gt}" --drop "${DROP:-}" \
  --threads "${THREADS:-1}" \
  ${DSLO_RUN:+--dslo-run "$DSLO_RUN"} \
  --weights "${WEIGHTS:-models/dslo_default.safetensors}" --reuse "${REUSE:-}" --json "$out/rows.json"
