"""python -m dslo_sim SEQ_POSES CALIB OUTDIR [--frames a:b] [--seed S]"""
from __future__ import annotations

import argparse
import sys
import time

from .kitti_io import read_poses
from .simulate import REALISM, parse_frames, simulate_sequence


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_sim", description=__doc__)
    ap.add_argument("poses", help="KITTI poses file (camera 0), e.g. /work/shared/kitti/poses/07.txt")
    ap.add_argument("calib", help="calib.txt whose Tr maps Velodyne to camera 0")
    ap.add_argument("outdir", help="output sequence folder (velodyne/, calib.txt, times.txt, poses.txt)")
    ap.add_argument("--frames", default=None, help="a:b, half-open range of frame indices")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--times", default=None, help="times.txt (default: next to calib.txt)")
    ap.add_argument("--realism", default="none", choices=REALISM,
                    help="none: instantaneous scans, as before; kitti: motion distortion, lasers that differ, "
                         "porous foliage, rough ground, hedges, moving cars; random: kitti with the seed's sensor "
                         "height, noise and dropout, distortion on ~70%% of 100-frame segments")
    ap.add_argument("--variant", type=int, default=0, help="with --realism random: which draw of the sensor")
    args = ap.parse_args(argv)
    frames = parse_frames(args.frames, len(read_poses(args.poses)))
    t0 = time.perf_counter()
    simulate_sequence(args.poses, args.calib, args.outdir, frames, args.seed, args.times,
                      log=lambda m: print(m, file=sys.stderr, flush=True), realism=args.realism, variant=args.variant)
    dt = time.perf_counter() - t0
    print(f"{len(frames)} frames in {dt:.1f} s ({1e3 * dt / len(frames):.0f} ms/frame)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
