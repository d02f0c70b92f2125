#!/usr/bin/env bash
# How models/dslo_default.safetensors was made (see models/MODEL_CARD.md). Resume-able: run it
# again to continue training. Needs ../shared/kitti (real KITTI trajectories and calibrations).
#   scripts/train_default_model.sh            simulate + cache (once), train, export
#   BUDGET=3600 scripts/train_default_model.sh   training time budget [s] (default 5400)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
kitti="$root/../shared/kitti"
py=.venv/bin/python
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

# Validation: simulated 07-10, frames 0-399 (also what the evaluation script reads).
for s in 07 08 09 10; do
  [[ -d data/sim/sequences/$s/velodyne ]] ||
    $py -m dslo_sim "$kitti/poses/$s.txt" "$kitti/sequences/$s/calib.txt" data/sim/sequences/$s --frames 0:400 --seed 0
done
[[ -f data/cache/07.npy ]] || $py -m dslo_train.cache data/cache --seqs 07,08,09,10 --sim-root data/sim/sequences --kitti "$kitti"
# Training: simulated 00-06, every frame, simulated and preprocessed straight into the cache.
[[ -f data/cache/02.npy ]] || $py -m dslo_train.cache data/cache --seqs 04,03,01,06,05,00,02 --seed 0 --kitti "$kitti"

$py -m dslo_train --cache data/cache --train-seqs 00,01,02,03,04,05,06 \
  --val-seqs 07,08,09,10 --out data/run_sim2048 --config sim2048 --batch-size 4 --threads 1 \
  --ckpt-every 600 --val-batches 8 --skip-missing --resume --time-budget "${BUDGET:-5400}" \
  --max-rss-mb 3500 --max-vm-gb 10
$py -m dslo_ref.export data/run_sim2048/best.pt models/dslo_default.safetensors
