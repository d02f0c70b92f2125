"""Build the preprocessed training cache.

    python -m dslo_train.cache OUTDIR --seqs 00,01,... [--kitti ROOT] [--sim-root DIR]
                                      [--frames a:b] [--seed S] [--num-points N] [--force]

For each sequence, frames come from a KITTI-layout folder when one has scans (``--kitti ROOT``:
ROOT/sequences/NN/velodyne, e.g. the real dataset, or ``--sim-root`` with dslo_sim output), and
are otherwise simulated in memory along ROOT/poses/NN.txt with dslo_sim (no scans written).

A sequence whose cache is complete and was built from the same source (the scans' folder, or the
simulator's world version, seed and realism), frames and point count is kept, not rebuilt, so a
command cut off halfway goes on where it stopped (`--force` rebuilds). A cache of an earlier
version of this tool, which does not record its source, is rebuilt.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path

from dslo_ref.config import get_config
from dslo_sim.simulate import REALISM, WORLD_VERSION, make_simulator, parse_frames

from .data import KittiSequence, build_cache

# The real KITTI trajectories and calibrations, laid out as ../shared/kitti beside the checkout.
# (python/dslo_train/cache.py: parents[2] is the checkout.)
_DEFAULT_KITTI = Path(__file__).resolve().parents[2].parent / "shared" / "kitti"


def already_cached(stem: Path, built_from: dict, cfg: dict) -> bool:
    """Whether stem's cache is complete (its .npy is renamed into place last, data.build_cache)
    and was built from `built_from` with cfg's points, sampling seed and preprocessing."""
    try:
        meta = json.loads(stem.with_name(stem.name + ".json").read_text())
    except (OSError, ValueError):
        return False
    return (stem.with_name(stem.name + ".npy").exists() and meta.get("built_from") == built_from
            and all(meta.get(k) == cfg[k] for k in ("num_points", "sample_seed", "preprocess")))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_train.cache", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("outdir")
    ap.add_argument("--seqs", required=True, help="comma-separated sequence names, e.g. 00,01")
    ap.add_argument("--kitti", default=str(_DEFAULT_KITTI), help="root with poses/NN.txt and sequences/NN/calib.txt (default: ../shared/kitti beside the checkout)")
    ap.add_argument("--sim-root", default=None, help="folder of KITTI-layout sequences with scans (NN/velodyne)")
    ap.add_argument("--frames", default=None, help="a:b, frame range to cache (default: all)")
    ap.add_argument("--seed", type=int, default=0, help="simulator world seed")
    ap.add_argument("--num-points", type=int, default=8192)
    ap.add_argument("--realism", default="none", choices=REALISM,
                    help="dslo_sim's realism profile for simulated sequences (random: the sensor drawn per "
                         "sequence, the sequence number its variant)")
    ap.add_argument("--force", action="store_true",
                    help="rebuild a sequence's cache even when one from the same source is complete")
    args = ap.parse_args(argv)
    cfg = get_config("full")
    cfg["num_points"] = args.num_points
    log = lambda m: print(m, file=sys.stderr, flush=True)
    root = Path(args.kitti)
    for name in args.seqs.split(","):
        t0 = time.perf_counter()
        stem = Path(args.outdir) / name
        scan_dir = Path(args.sim_root) / name if args.sim_root else root / "sequences" / name
        scans = (scan_dir / "velodyne").is_dir()
        built_from = ({"scans": str(scan_dir.resolve())} if scans else
                      {"trajectory": str((root / "poses" / f"{name}.txt").resolve()),
                       "world": WORLD_VERSION, "seed": args.seed, "realism": args.realism})
        built_from["frames"] = args.frames or "all"
        if not args.force and already_cached(stem, built_from, cfg):
            log(f"{name}: cached already ({stem}.npy, the same source and frames; --force rebuilds)")
            continue
        if scans:
            seq = KittiSequence(scan_dir)
            frames = parse_frames(args.frames, len(seq))
            build_cache(((i, seq.scan(i)) for i in frames), len(frames), seq.Tr, seq.poses, cfg, stem, log,
                        meta={"built_from": built_from})
        else:
            poses_path = root / "poses" / f"{name}.txt"
            calib = root / "sequences" / name / "calib.txt"
            variant = int(name) if name.isdigit() else zlib.crc32(name.encode())
            sim = make_simulator(poses_path, calib, args.seed, args.realism, variant=variant)
            frames = parse_frames(args.frames, len(sim.poses_cam))
            # The poses the simulator drives (consistent_heights') are the ground truth.
            build_cache(((i, sim.scan(i)) for i in frames), len(frames), sim.Tr, sim.poses_cam, cfg,
                        stem, log, meta={"world": WORLD_VERSION, "built_from": built_from})
        n = len(frames)
        dt = time.perf_counter() - t0
        log(f"{name}: {n} frames cached in {dt:.0f} s ({1e3 * dt / max(n, 1):.0f} ms/frame)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
