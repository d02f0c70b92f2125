#!/usr/bin/env bash
# How models/dslo_default.safetensors was made (see models/MODEL_CARD.md for the phases of the
# shipped run). Resume-able: run it again to continue training from data/run_sim2048/last.pt.
# Needs ../shared/kitti (real KITTI trajectories and calibrations).
#   scripts/train_default_model.sh               simulate + cache (once), train, export
#   BUDGET=3600 scripts/train_default_model.sh   training time budget [s] (default 5400)
#   LR=3e-4 scripts/train_default_model.sh       learning rate of this run (default 1e-3)
#   CHAIN=6 scripts/train_default_model.sh       consecutive pairs a sample, the LSTM state relayed
#                                                through them (default 2: docs/network.md's three frames;
#                                                layer_graph.md A10). Memory grows with it:
#                                                MAX_RSS_MB (default 3500 a process) stops cleanly.
#   NPROC=1 scripts/train_default_model.sh       processes (default 2: torchrun, one thread and a
#                                                batch of 4 each, so batch 8 in all; on this 2-core
#                                                machine ~4 samples/s against ~2.7 for one process
#                                                with 2 threads). With CUDA each process takes
#                                                one GPU: set NPROC to the number of GPUs.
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

nproc=${NPROC:-2}
if (( nproc > 1 )); then
  launch=(.venv/bin/torchrun --standalone --nproc_per_node="$nproc" -m dslo_train)
else
  launch=($py -m dslo_train)
fi
export PYTHONPATH="$root/python"
"${launch[@]}" --cache data/cache --train-seqs 00,01,02,03,04,05,06 \
  --val-seqs 07,08,09,10 --out data/run_sim2048 --config sim2048 --batch-size 4 --threads 1 \
  --ckpt-every 900 --val-batches 8 --skip-missing --resume --lr "${LR:-1e-3}" --time-budget "${BUDGET:-5400}" \
  --chain "${CHAIN:-2}" --max-rss-mb "${MAX_RSS_MB:-3500}" --max-vm-gb "${MAX_VM_GB:-10}"
$py -m dslo_ref.export data/run_sim2048/best.pt models/dslo_default.safetensors
