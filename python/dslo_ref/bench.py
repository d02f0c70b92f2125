"""Wall-clock time of the PyTorch reference stream per frame (eager, CPU), on the synthetic scene.

    python -m dslo_ref.bench [--config full|small] [--frames 12] [--threads 1]
                             [--no-reuse] [--no-seqinit] [--weights FILE]

Prints the environment, then p50/p90/max over the frames after the first two (the first frame
has no pair, the second runs the coarse estimate and warms up).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
import torch

from . import scene
from .export import random_model
from .odometry import ReferenceOdometry, StreamOptions
from .weights import folded_copy, load_folded_model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_ref.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", choices=("small", "full"), default="full")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-reuse", action="store_true")
    ap.add_argument("--no-seqinit", action="store_true")
    ap.add_argument("--weights", default=None, help="a weights file (default: seeded random)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = (load_folded_model(args.weights) if args.weights
             else folded_copy(random_model(0, args.config)))
    options = StreamOptions(reuse_pyramid=not args.no_reuse, sequential_init=not args.no_seqinit)
    scans = [scene.scan(t) for t in range(args.frames)]
    stream = ReferenceOdometry(model, scene.KITTI_TR_00, options)
    times = []
    for s in scans:
        start = time.perf_counter()
        stream.push(s)
        times.append((time.perf_counter() - start) * 1e3)
    steady = np.array(times[2:])
    print(f"# torch {torch.__version__}, {torch.backends.cpu.get_cpu_capability()}, "
          f"{args.threads} thread(s), {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    print(f"# config {args.config} (N = {model.cfg['num_points']}), reuse_pyramid "
          f"{options.reuse_pyramid}, sequential_init {options.sequential_init}, "
          f"{len(steady)} steady frames")
    print(f"frame ms: p50 {np.percentile(steady, 50):.1f}  p90 {np.percentile(steady, 90):.1f}  "
          f"max {steady.max():.1f}  (first pair {times[1]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
