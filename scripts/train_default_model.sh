#!/usr/bin/env bash
# How the default model is trained (models/MODEL_CARD.md gives the phases of the shipped run).
# Resume-able: run it again to continue from $RUN/last.pt. Needs ../shared/kitti (the real KITTI
# trajectories, calibrations and timestamps).
#
# Data: simulated along KITTI 00-06 (training) with dslo_sim's "random" realism profile (motion
# distortion on ~70 % of 100-frame segments, lasers that differ, porous foliage, rough ground,
# moving cars; sensor height, noise and dropout drawn per sequence), preprocessed once into
# $CACHE; plus instantaneous scans (no realism) of 00 and 02 frames 0-1999 and 05 frames 0-999,
# ~25 % of the frames, in $CLEAN_CACHE, trained as sequences 20, 22 and 25 of $MIX (a folder of
# links to both caches): a model trained on distorted scans alone gets better on those and worse
# on instantaneous ones (models/MODEL_CARD.md, "Choosing a checkpoint"). CLEAN=0 trains on
# $CACHE alone. Validation (checkpoint choice): 07-10 frames 0-399 simulated with another seed (1), so
# that no frame of the evaluation table (seed 0) chooses a checkpoint: preprocessed into $CACHE
# for the per-pair validation, and as scans (twice: with that realism and without) for the
# validation by drift (dslo_train.stream_val: the checkpoint through the C++ stream, RTE / RRE
# against the floor, the mean over both worlds' sequences), which chooses best.pt (--best-by drift).
#
#   scripts/train_default_model.sh                 simulate + cache (once), train
#   BUDGET=3600 scripts/train_default_model.sh     training time budget [s] (default 5400)
#   INIT=FILE                                      a new run starts from this weights file
#                                                  (default models/dslo_default.safetensors;
#                                                  INIT= for random weights)
#   LR=1e-4 CHAIN=6 NPROC=2                        learning rate, pairs a sample (the state relayed
#                                                  through them), processes (torchrun, one thread
#                                                  and a batch of 4 each)
#   TEMPORAL=0                                     relay no state along the chains (the stream the
#                                                  engine runs by default; --no-temporal)
#   MIRROR=0.5                                     probability a sample is mirrored left-right
#                                                  (dslo_train.data.Augmentation.mirror)
#   WARMUP=300                                     ramp the lr linearly over the run's first 300
#                                                  steps (--warmup-steps; default 0: none)
#   CHAIN_ROT=1                                    add this weight times the chain's accumulated
#                                                  rotation error to the loss (--chain-rotation-weight,
#                                                  dslo_train/chain_loss.py; default 0: the reference's
#                                                  loss alone)
#   LOSS_WEIGHTS=initial                           a run from INIT starts the loss's s_t, s_q at
#                                                  (0, -2.5), as phases 2 and 3 did (--loss-weights;
#                                                  default equilibrium: where the loss is lowest)
#   PRODUCTS=library                               the MLPs' products through the library's
#                                                  kernels, or torch's (--products; default auto:
#                                                  whichever a short probe at the start times
#                                                  faster on this machine, python/README.md)
#   MALLOC=glibc                                   the heap allocator (default tcmalloc, preloaded
#                                                  where libtcmalloc_minimal.so.4 is installed:
#                                                  ~0.1 s a step less in the kernel, python/README.md)
#   EMA=0.998                                      keep a moving average of the weights (decay a
#                                                  step; dslo_train.ema), scored and saved as
#                                                  $RUN/ema.pt (default 0: none, the shipped recipe)
#   EPOCH_SAMPLES=4000 LR_DECAY_EPOCHS=8           an "epoch" of this many samples; lr x0.7 every
#                                                  LR_DECAY_EPOCHS of them
#   RUN=data/run_x1 CACHE=data/cache_random        run and cache folders
#   CLEAN_CACHE=data/cache_clean MIX=data/cache_mix the instantaneous scans' cache, the links
#   VAL_RANDOM=data/sim_val/sequences              the validation scans, with realism and without
#   VAL_CLEAN=data/sim_val_clean/sequences         (simulated once); VAL_STREAM=ROOT[,ROOT...]
#                                                  replaces both
#   CKPT_EVERY=1200                                seconds between checkpoints (each validates:
#                                                  ~1-3 min for the stream over each 1 600 frames);
#                                                  every checkpoint is also kept as
#                                                  $RUN/step_NNNNNN.pt (--keep-checkpoints), for
#                                                  python -m dslo_train.average
#   MAX_RSS_MB=8000                                stop cleanly above this (a process)
#   EXPORT=1                                       export $RUN/best.pt to models/dslo_default.safetensors
#   AVERAGE="629 988 1313"                         no training: the mean of those steps'
#                                                  checkpoints ($RUN/step_NNNNNN.pt,
#                                                  dslo_train.average) into $RUN/average.pt,
#                                                  exported to models/dslo_default.safetensors
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
kitti="$root/../shared/kitti"
py=.venv/bin/python
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
export PYTHONPATH="$root/python"
cache=${CACHE:-data/cache_random}
run=${RUN:-data/run_x1}

# dslo_train.cache keeps a sequence whose cache is complete and was built from the same source
# (trajectory, world version, seed, realism, frames) and rebuilds the others: missing, cut off, or
# of an earlier world (dslo_sim.simulate.WORLD_VERSION; heights-v3 changed 00, 02, 05, 08 and 09;
# the shipped model was trained on the earlier world).
$py -m dslo_train.cache "$cache" --seqs 04,03,01,06,05,00,02 --seed 0 --realism random --kitti "$kitti"
$py -m dslo_train.cache "$cache" --seqs 07,08,09,10 --seed 1 --realism random --frames 0:400 --kitti "$kitti"
train_seqs=00,01,02,03,04,05,06
train_cache=$cache
if [[ ${CLEAN:-1} == 1 ]]; then
  clean=${CLEAN_CACHE:-data/cache_clean}
  mix=${MIX:-data/cache_mix}
  $py -m dslo_train.cache "$clean" --seqs 00,02 --frames 0:2000 --seed 0 --realism none --kitti "$kitti"
  $py -m dslo_train.cache "$clean" --seqs 05 --frames 0:1000 --seed 0 --realism none --kitti "$kitti"
  mkdir -p "$mix"
  # Links, not copies (the caches are ~4 GB); the instantaneous 00 becomes sequence 20, etc.
  cache_abs=$(realpath "$cache") clean_abs=$(realpath "$clean")
  for f in "$cache_abs"/*; do ln -sfn "$f" "$mix/$(basename "$f")"; done
  for s in 00 02 05; do
    for f in "$clean_abs/$s".*; do ln -sfn "$f" "$mix/2${s#0}${f#"$clean_abs/$s"}"; done
  done
  train_seqs+=,20,22,25
  train_cache=$mix
fi
# Two validation worlds, because candidates rank differently on distorted and on instantaneous
# scans (models/MODEL_CARD.md "Choosing a checkpoint"): the cache's validation frames as scans
# (seed 1, random realism, variant = sequence), and the same frames without realism.
val_random=${VAL_RANDOM:-data/sim_val/sequences}
val_clean=${VAL_CLEAN:-data/sim_val_clean/sequences}
# (Re-simulated when incomplete or of an earlier world version, which realism.txt records.)
world=$($py -c 'from dslo_sim.simulate import WORLD_VERSION; print(WORLD_VERSION)')
current() { [[ $(ls "$1/velodyne" 2>/dev/null | wc -l) -eq 400 ]] && grep -qw "$world" "$1/realism.txt" 2>/dev/null; }
for s in 07 08 09 10; do
  current "$val_random/$s" ||
    $py -m dslo_sim "$kitti/poses/$s.txt" "$kitti/sequences/$s/calib.txt" "$val_random/$s" \
      --frames 0:400 --seed 1 --realism random --variant $((10#$s))
  current "$val_clean/$s" ||
    $py -m dslo_sim "$kitti/poses/$s.txt" "$kitti/sequences/$s/calib.txt" "$val_clean/$s" \
      --frames 0:400 --seed 1 --realism none
done
val_stream=${VAL_STREAM:-$val_random,$val_clean}

nproc=${NPROC:-2}
if (( nproc > 1 )); then
  launch=(.venv/bin/torchrun --standalone --nproc_per_node="$nproc" -m dslo_train)
else
  launch=($py -m dslo_train)
fi
# The trainer's allocator (inherited by torchrun's workers; the run's log records it as "malloc").
if [[ ${MALLOC:-tcmalloc} == tcmalloc ]]; then
  tcmalloc=$(/sbin/ldconfig -p 2>/dev/null | awk '/libtcmalloc_minimal\.so\.4 /{print $NF; exit}')
  if [[ -n $tcmalloc ]]; then
    launch=(env LD_PRELOAD="$tcmalloc${LD_PRELOAD:+:$LD_PRELOAD}" "${launch[@]}")
  else
    echo "[train] libtcmalloc_minimal.so.4 not found (scripts/install_deps.sh installs it): glibc's malloc" >&2
  fi
elif [[ $MALLOC != glibc ]]; then
  echo "[train] MALLOC must be tcmalloc or glibc, got '$MALLOC'" >&2; exit 2
fi
init=()
[[ -n ${INIT-models/dslo_default.safetensors} ]] && init=(--init-weights "${INIT-models/dslo_default.safetensors}")
if [[ -z ${AVERAGE:-} ]]; then
  "${launch[@]}" --cache "$train_cache" --train-seqs "$train_seqs" \
    --val-seqs 07,08,09,10 --out "$run" --config sim2048 --batch-size 4 --threads 1 \
    --ckpt-every "${CKPT_EVERY:-1200}" --val-batches 8 --val-stream "$val_stream" --best-by drift \
    --skip-missing --resume --keep-checkpoints --lr "${LR:-1e-4}" --mirror "${MIRROR:-0.5}" --time-budget "${BUDGET:-5400}" \
    --chain "${CHAIN:-6}" --epoch-samples "${EPOCH_SAMPLES:-4000}" --lr-decay-epochs "${LR_DECAY_EPOCHS:-8}" --warmup-steps "${WARMUP:-0}" \
    --chain-rotation-weight "${CHAIN_ROT:-0}" --loss-weights "${LOSS_WEIGHTS:-equilibrium}" \
    --products "${PRODUCTS:-auto}" \
    --max-rss-mb "${MAX_RSS_MB:-8000}" --max-vm-gb "${MAX_VM_GB:-16}" --ema "${EMA:-0}" "${init[@]}" \
    $([[ ${TEMPORAL:-1} == 0 ]] && echo --no-temporal)
fi
if [[ -n ${AVERAGE:-} ]]; then
  ckpts=()
  for step in $AVERAGE; do ckpts+=("$(printf '%s/step_%06d.pt' "$run" "$step")"); done
  $py -m dslo_train.average "$run/average.pt" "${ckpts[@]}"
  $py -m dslo_ref.export "$run/average.pt" models/dslo_default.safetensors
elif [[ ${EXPORT:-0} == 1 ]]; then
  $py -m dslo_ref.export "$run/best.pt" models/dslo_default.safetensors
fi
