"""Validation by drift: a checkpoint run as users run it, over whole validation sequences.

The trainer's per-pair validation (train.validate) measures each pair's error; drift is what
the table scores, and it is mostly a bias a frame that is small against a pair's error
(models/MODEL_CARD.md, "Where the drift comes from"): a run's validation loss fell while its
drift on the table grew 1.5x. This validation exports the model (BatchNorm folded, as shipped),
runs it through the C++ stream (`dslo.Odometry`, the bindings; the network alone, no
refinement) on KITTI-layout sequences of scans (not the table's: the trainer's validation
sequences, simulated with another seed), and scores each with the devkit metric against the
lagged-ground-truth floor on the same frames:

    drift = mean over the sequences of (RTE / RTE_floor + RRE / RRE_floor) / 2

(1 is the floor; the issue's target is below 1 in both; a term whose floor is 0 is left out).
`python -m dslo_train --val-stream ROOT --best-by drift` keeps the checkpoint of lowest drift as
best.pt.

    python -m dslo_train.stream_val WEIGHTS ROOT[,ROOT2...] [--seqs 07,08,09,10] [--threads 1]

Several roots (validation worlds: e.g. one simulated with distortion and one without) give one
drift over all their sequences.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .data import KittiSequence
from .metrics import forward_motion_ratio, kitti_metrics, lagged_ground_truth, rotation_bias


def stream_poses(model, seq: KittiSequence, threads: int = 1) -> np.ndarray:
    """T_world_cur of every scan of seq through one dslo.Odometry stream (the engine's own
    fallback pose for a frame it cannot estimate), (n, 4, 4)."""
    import dslo
    odo = dslo.Odometry(model, T_cam_lidar=seq.Tr, options=dslo.OdometryOptions(num_threads=threads))
    times = seq.timestamps()
    return np.stack([odo.push(seq.scan(i), times[i]).T_world_cur for i in range(len(seq))])


def score(est: np.ndarray, gt: np.ndarray) -> dict:
    """Devkit metric, floor, drift ratio, rotation bias and forward ratio of one sequence."""
    gt = np.einsum("ij,njk->nik", np.linalg.inv(gt[0]), gt)  # the stream starts at identity
    m, floor = kitti_metrics(est, gt), kitti_metrics(lagged_ground_truth(gt), gt)
    if m["segments"] == 0:
        raise ValueError(f"a validation sequence of {len(gt)} frames is shorter than 100 m")
    # A term whose floor is 0 (e.g. no rotation at all on a straight, steady path) cannot be
    # compared with it and is left out.
    ratios = [m[k] / floor[k] for k in ("rte_pct", "rre_deg_per_100m") if floor[k] > 1e-9]
    if not ratios:
        raise ValueError(f"a validation sequence of {len(gt)} frames on which the floor makes no error")
    drift = float(np.mean(ratios))
    return {"rte_pct": float(m["rte_pct"]), "rre_deg_per_100m": float(m["rre_deg_per_100m"]),
            "floor_rte_pct": float(floor["rte_pct"]), "floor_rre_deg_per_100m": float(floor["rre_deg_per_100m"]),
            "drift": float(drift), **rotation_bias(est, gt),
            "forward_ratio_mean": forward_motion_ratio(est, gt)["forward_ratio_mean"]}


def validate_stream(weights: str | Path, seq_dirs: list, threads: int = 1) -> dict:
    """The drift validation of a weights file over the sequence folders (see the docstring).
    -> {"val_drift", "val_stream_rte_pct", "val_stream_rre_deg_per_100m",
        "val_stream_bias_deg", "val_stream": {name: score(...)}}."""
    import dslo
    model = dslo.Model.load(str(weights))
    per_seq = {}
    names = [Path(d).name for d in seq_dirs]
    for d, name in zip(seq_dirs, names):
        seq = KittiSequence(d)
        if seq.poses is None or len(seq) < 2:
            raise ValueError(f"{d}: a validation sequence needs scans and poses.txt")
        # Sequences of several worlds share their names (07 ...): then the folder names them.
        key = name if names.count(name) == 1 else str(d)
        per_seq[key] = score(stream_poses(model, seq, threads), seq.poses[:len(seq)])
    rows = list(per_seq.values())
    return {"val_drift": float(np.mean([r["drift"] for r in rows])),
            "val_stream_rte_pct": float(np.mean([r["rte_pct"] for r in rows])),
            "val_stream_rre_deg_per_100m": float(np.mean([r["rre_deg_per_100m"] for r in rows])),
            "val_stream_bias_deg": [round(float(x), 5) for x in np.mean([r["rotation_bias_deg"] for r in rows], 0)],
            "val_stream": per_seq}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_train.stream_val", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights")
    ap.add_argument("root", help="folder of sequence folders (NN/velodyne, NN/calib.txt, NN/poses.txt), or "
                                 "several comma-separated (every sequence of each weighs alike)")
    ap.add_argument("--seqs", default="07,08,09,10")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    dirs = [Path(r) / s for r in args.root.split(",") if r for s in args.seqs.split(",") if s]
    print(json.dumps(validate_stream(args.weights, dirs, args.threads), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
