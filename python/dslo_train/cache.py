"""Build the preprocessed training cache.

    python -m dslo_train.cache OUTDIR --seqs 00,01,... [--kitti ROOT] [--sim-root DIR]
                                      [--frames a:b] [--seed S] [--num-points N]

For each sequence, frames come from a KITTI-layout folder when one has scans (``--kitti ROOT``:
ROOT/sequences/NN/velodyne, e.g. the real dataset, or ``--sim-root`` with dslo_sim output), and
are otherwise simulated in memory along ROOT/poses/NN.txt with dslo_sim (no scans written).
"""
from __future__ import annotations

import argparse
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
    args = ap.parse_args(argv)
    cfg = get_config("full")
    cfg["num_points"] = args.num_points
    log = lambda m: print(m, file=sys.stderr, flush=True)
    root = Path(args.kitti)
    for name in args.seqs.split(","):
        t0 = time.perf_counter()
        scan_dir = Path(args.sim_root) / name if args.sim_root else root / "sequences" / name
        if (scan_dir / "velodyne").is_dir():
            seq = KittiSequence(scan_dir)
            frames = parse_frames(args.frames, len(seq))
            build_cache(((i, seq.scan(i)) for i in frames), len(frames), seq.Tr, seq.poses, cfg, Path(args.outdir) / name, log)
        else:
            poses_path = root / "poses" / f"{name}.txt"
            calib = root / "sequences" / name / "calib.txt"
            variant = int(name) if name.isdigit() else zlib.crc32(name.encode())
            sim = make_simulator(poses_path, calib, args.seed, args.realism, variant=variant)
            frames = parse_frames(args.frames, len(sim.poses_cam))
            # The poses the simulator drives (consistent_heights') are the ground truth.
            build_cache(((i, sim.scan(i)) for i in frames), len(frames), sim.Tr, sim.poses_cam, cfg,
                        Path(args.outdir) / name, log, meta={"world": WORLD_VERSION})
        n = len(frames)
        dt = time.perf_counter() - t0
        log(f"{name}: {n} frames cached in {dt:.0f} s ({1e3 * dt / max(n, 1):.0f} ms/frame)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
