"""Timings of the Python bindings (bindings/python/README.md, "Measured"): what push() adds to the
library's own time a frame, and the selection kernels against the PyTorch reference
(python/dslo_ref/selection.py) on LiDAR points, with equal results checked.

    .venv/bin/python bench/bindings_bench.py SEQ [--weights F] [--batch 8] [--threads 1]

SEQ is a KITTI-format folder (build/tools/dslo_synth SEQ --frames 20 makes one). Not a test:
run it on a quiet machine.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

import dslo

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))
from dslo_ref.selection import ball_query, farthest_point_sample, knn  # noqa: E402


def best_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return min(times)


def push_overhead(seq: Path, weights: str, threads: int):
    line = next(x for x in (seq / "calib.txt").read_text().splitlines() if x.startswith("Tr:"))
    Tr = np.array([float(v) for v in line.split()[1:]]).reshape(3, 4)
    scans = [np.fromfile(f, np.float32).reshape(-1, 4) for f in sorted((seq / "velodyne").glob("*.bin"))]
    model = dslo.Model.load(weights)
    for label, make in (("float32 (N, 4), in place", lambda a: a), ("float64 (N, 4), copied", lambda a: a.astype(np.float64))):
        inputs = [make(s) for s in scans]
        odo = dslo.Odometry(model, T_cam_lidar=Tr, options=dslo.OdometryOptions(num_threads=threads))
        extra, total = [], []
        for i, pts in enumerate(inputs):
            t0 = time.perf_counter()
            r = odo.push(pts, timestamp=0.1 * i)
            wall = (time.perf_counter() - t0) * 1e3
            if i:
                extra.append(wall - r.timings.total)
                total.append(r.timings.total)
        print(f"push, {label}: library {statistics.median(total):.1f} ms a frame, the bindings add "
              f"{1e3 * statistics.median(extra):.0f} us (median over {len(extra)} frames, "
              f"{len(scans[0])} points)")


def kernels(seq: Path, batch: int, threads: int, repeat: int):
    rng = np.random.default_rng(0)
    scans = [np.fromfile(f, np.float32).reshape(-1, 4)[:, :3] for f in sorted((seq / "velodyne").glob("*.bin"))]
    n, m, k = 8192, 2048, 32
    x = np.stack([s[rng.choice(len(s), n, replace=False)] for s in scans[:batch]]).astype(np.float32)
    tx = torch.from_numpy(x)
    idx = dslo.fps(x, m)
    q = np.ascontiguousarray(np.take_along_axis(x, idx[..., None], axis=1))
    tq = torch.from_numpy(q)
    cases = [
        (f"fps {n} -> {m}", lambda: dslo.fps(x, m, num_threads=threads),
         lambda: farthest_point_sample(tx, m)),
        (f"knn k={k}, {m} in {n}", lambda: dslo.knn(q, x, k, num_threads=threads), lambda: knn(tq, tx, k)),
        (f"ball_query r=1 k={k}, {m} in {n}", lambda: dslo.ball_query(q, x, 1.0, k, num_threads=threads),
         lambda: ball_query(tq, tx, 1.0, k)),
    ]
    print(f"kernels, B = {batch}, dslo num_threads={threads}, torch threads={torch.get_num_threads()}:")
    for name, ours, ref in cases:
        assert np.array_equal(ours(), ref().numpy()), name
        a, b = best_ms(ours, repeat), best_ms(ref, max(1, repeat // 2))
        print(f"  {name:34s} dslo {a:8.2f} ms   reference {b:9.2f} ms   x{b / a:.0f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seq", type=Path)
    ap.add_argument("--weights", default=dslo.default_model_path())
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1, help="dslo's and torch's threads")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    push_overhead(args.seq, args.weights, args.threads)
    for b in sorted({1, args.batch}):
        kernels(args.seq, b, args.threads, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
