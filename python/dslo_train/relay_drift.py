"""How a model's pair error depends on how often its LSTM state has been relayed.

    python -m dslo_train.relay_drift WEIGHTS --cache data/cache --seq 07 [--frames 400]

WEIGHTS is an exported .safetensors file or a trainer checkpoint (.pt). The cached frames of one
sequence run as a stream (sequential initialisation, state relayed every pair), once with the
temporal switch on and once off; the table gives the mean level-0 error per pair and the mean
|c|, |E3| of the state, by the pair's index in the stream. A model trained on docs/network.md's
three-frame samples only saw the state after one relay (layer_graph.md A10).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from dslo_ref.export import load_checkpoint
from dslo_ref.model import DSLO
from dslo_ref.weights import load_folded_model

from .data import CachedSequence, matrix_to_quat_wxyz
from .train import pose_errors

BINS = ((1, 2), (2, 3), (3, 10), (10, 50), (50, None))


def load_model(path: str) -> DSLO:
    if path.endswith(".pt"):
        return load_checkpoint(path)[0]
    return load_folded_model(path).eval()


@torch.no_grad()
def stream_errors(model: DSLO, seq: CachedSequence, frames: int, temporal: bool) -> np.ndarray:
    """Rows (pair index k = 1.., translation error [m], rotation error [deg], mean |c|, mean |E3|)
    for the pairs (k in k-1) of the first `frames` cached frames."""
    n_pts = model.cfg["num_points"]
    prev = init = state = None
    rows = []
    for k in range(min(frames, len(seq))):
        pyr = model.build_pyramid(torch.from_numpy(seq.frame_points(k, n_pts)).unsqueeze(0))
        if prev is not None:
            out = model.forward_pair(pyr, prev, init=init, state=state if temporal else None)
            T = np.linalg.inv(seq.poses[k - 1]) @ seq.poses[k]
            q_gt = torch.tensor(matrix_to_quat_wxyz(T[:3, :3]), dtype=torch.float32)[None]
            t_gt = torch.tensor(T[:3, 3], dtype=torch.float32)[None]
            t_err, r_err = pose_errors(out.pose, q_gt, t_gt)
            c, E = out.state
            rows.append((k, t_err.item(), r_err.item(), c.abs().mean().item(), E.abs().mean().item()))
            init, state = out.pose, out.state
        prev = pyr
    return np.array(rows)


def summarize(rows: np.ndarray) -> list:
    """Per bin of pair indices: (label, pairs, mean t err, mean r err, mean |c|, mean |E3|)."""
    out = []
    for lo, hi in BINS:
        sel = rows[(rows[:, 0] >= lo) & ((rows[:, 0] < hi) if hi else True)]
        if len(sel):
            label = f"{lo}" if hi == lo + 1 else f"{lo}-{int(sel[-1, 0])}"
            out.append((label, len(sel), *sel[:, 1:].mean(axis=0)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_train.relay_drift", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights")
    ap.add_argument("--cache", required=True, help="folder of preprocessed caches")
    ap.add_argument("--seq", default="07")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_model(args.weights)
    seq = CachedSequence(f"{args.cache}/{args.seq}")
    if seq.num_points < model.cfg["num_points"]:
        print(f"error: cache {args.cache}/{args.seq} has {seq.num_points} points a frame, the model "
              f"needs {model.cfg['num_points']}", file=sys.stderr)
        return 2
    print(f"| pairs | n | temporal on: t err m | r err deg | mean abs c | mean abs E3 "
          f"| temporal off: t err m | r err deg |")
    print("|---|---|---|---|---|---|---|---|")
    on = summarize(stream_errors(model, seq, args.frames, True))
    off = summarize(stream_errors(model, seq, args.frames, False))
    for a, b in zip(on, off):
        print(f"| {a[0]} | {a[1]} | {a[2]:.4f} | {a[3]:.3f} | {a[4]:.3f} | {a[5]:.3f} | {b[2]:.4f} | {b[3]:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
