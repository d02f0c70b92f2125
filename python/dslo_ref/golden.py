"""Golden vectors for the C++ engine (tests/data/README.md describes every file and name).

    python -m dslo_ref.golden OUTDIR

Runs the reference stream on the synthetic scene of dslo_ref.scene (4 frames) with seeded
untrained weights: stage by stage with the small config, poses only with the full config, plus
the ablation switches. Float32 on the CPU with one thread; the output is a pure function of the
code, numpy and torch versions and the CPU's kernel path, bit for bit. (The metadata records
torch, numpy, the CPU capability and the threads, which do not pin the kernel path down: see
tests/data/README.md, "Reproducibility".)
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from typing import Dict

import numpy as np
import torch

from . import scene
from .config import config_to_json
from .export import random_model
from .odometry import ReferenceOdometry, StreamOptions
from .weights import fold_batchnorm, load_folded_model, safetensors_bytes, serialize

NUM_FRAMES = 4
STAGE_FRAMES = 3   # frames recorded stage by stage (small config, default switches)
SEEDS = {"small": 1, "full": 2}
VARIANTS = {
    "default": StreamOptions(),
    "reuse_off": StreamOptions(reuse_pyramid=False),
    "seqinit_off": StreamOptions(sequential_init=False),
    "temporal_off": StreamOptions(temporal=False),
    "relay_nearest": StreamOptions(relay="nearest"),
}
FILES = ("golden_scans.safetensors", "golden_small_weights.safetensors",
         "golden_small.safetensors", "golden_full_weights.safetensors",
         "golden_full.safetensors")


def environment() -> Dict[str, str]:
    """What the bits depend on besides the code."""
    return {"torch": torch.__version__, "numpy": np.__version__,
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "threads": "1"}


def _np(t: torch.Tensor) -> np.ndarray:
    a = t.detach().cpu()
    if a.dim() > 0 and a.shape[0] == 1 and a.dim() > 1:
        a = a[0]                                     # drop the batch of one
    a = a.numpy()
    if a.dtype == np.int64:
        return a.astype(np.int32)
    return a.astype(np.float32, copy=False)


def run_variant(model, scans, options: StreamOptions, stages: bool) -> Dict[str, np.ndarray]:
    """Frames 0..3 through a ReferenceOdometry. stages: every intermediate of the trace, else
    the poses, the preprocessed points and the FPS indices only."""
    stream = ReferenceOdometry(model, scene.KITTI_TR_00, options)
    out: Dict[str, np.ndarray] = {}
    for t, s in enumerate(scans):
        trace: Dict[str, torch.Tensor] = {}
        res = stream.push(s, trace=trace)
        for name, value in trace.items():
            # Frames 0-2 cover the first frame, a coarse first pair and a sequential pair with
            # relayed state; frame 3 repeats frame 2's path, so only its poses are kept.
            keep = (stages and t < STAGE_FRAMES) or name.startswith("pose.") or \
                name == "preprocessed" or name.endswith(".fps_idx")
            if keep:
                out[f"f{t}.{name}"] = _np(value)
        out[f"f{t}.points_kept"] = np.array([res.points_kept], dtype=np.int32)
        if res.status == "ok":
            out[f"f{t}.T_prev_cur"] = res.T_prev_cur.astype(np.float32)
            out[f"f{t}.T_world_cur"] = res.T_world_cur.astype(np.float32)
            out[f"f{t}.init_coarse"] = np.array([res.init == "coarse"], dtype=np.int32)
    return out


def generate(outdir: str) -> Dict[str, str]:
    """Writes every golden file into outdir; returns file name -> sha256. Runs on one thread
    (the caller's thread count is restored afterwards)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _generate(outdir)
    finally:
        torch.set_num_threads(threads)


def _generate(outdir: str) -> Dict[str, str]:
    os.makedirs(outdir, exist_ok=True)
    scans = [scene.scan(t) for t in range(NUM_FRAMES)]
    env = environment()
    blobs: Dict[str, bytes] = {}
    arrays = {"Tr": scene.KITTI_TR_00.astype(np.float32)}
    for t, s in enumerate(scans):
        arrays[f"f{t}.scan"] = s
        if t > 0:
            arrays[f"f{t}.gt.T_prev_cur"] = scene.relative_pose_camera(t).astype(np.float32)
    blobs["golden_scans.safetensors"] = safetensors_bytes(
        arrays, {"generator": "python -m dslo_ref.golden", "scene": "dslo_ref.scene", **env})
    for config in ("small", "full"):
        seed = SEEDS[config]
        unfolded = random_model(seed, config)
        weights_name = f"golden_{config}_weights.safetensors"
        blobs[weights_name] = serialize(
            fold_batchnorm(unfolded), unfolded.cfg,
            f"untrained: dslo_ref.export --random --seed {seed} --config {config}")
        path = os.path.join(outdir, weights_name)
        with open(path, "wb") as f:
            f.write(blobs[weights_name])
        model = load_folded_model(path)   # run exactly what the engine will load
        result: Dict[str, np.ndarray] = {}
        for variant, options in VARIANTS.items():
            got = run_variant(model, scans, options, stages=(config == "small" and
                                                              variant == "default"))
            prefix = "" if variant == "default" else f"{variant}."
            for name, value in got.items():
                if prefix and ".pose." not in name and not name.endswith(("T_prev_cur",
                                                                          "T_world_cur",
                                                                          "init_coarse")):
                    continue   # variants record their poses only
                result[prefix + name] = value
        meta = {"generator": "python -m dslo_ref.golden", "weights": weights_name,
                "weights_sha256": hashlib.sha256(blobs[weights_name]).hexdigest(),
                "config": config_to_json(model.cfg), "variants": json.dumps(list(VARIANTS)),
                **env}
        blobs[f"golden_{config}.safetensors"] = safetensors_bytes(result, meta)
    hashes = {}
    for name in FILES:
        with open(os.path.join(outdir, name), "wb") as f:
            f.write(blobs[name])
        hashes[name] = hashlib.sha256(blobs[name]).hexdigest()
    with open(os.path.join(outdir, "golden_sha256.json"), "w") as f:
        json.dump({"environment": env, "sha256": hashes}, f, indent=1, sort_keys=True)
        f.write("\n")
    return hashes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_ref.golden", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("outdir")
    args = ap.parse_args(argv)
    for name, digest in generate(args.outdir).items():
        print(f"{digest}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
