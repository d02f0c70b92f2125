"""Weight averaging of trainer checkpoints: the checkpoints' weights, averaged tensor by tensor.

    python -m dslo_train.average OUT.pt CKPT.pt CKPT.pt [...]
    python -m dslo_ref.export OUT.pt OUT.safetensors          then as any checkpoint

Why: the model's drift is mostly a bias a frame (models/MODEL_CARD.md, "Where the drift comes
from") that moves by ~0.01 deg a frame from one checkpoint to the next of the same run, while
the per-pair loss hardly changes: each checkpoint is one draw of that bias. Averaging the weights
of checkpoints of one run (stochastic weight averaging) averages the draws: on the validation
scans two checkpoints that drifted 4.04 and 5.15 x the floor averaged to 3.75.

Every floating-point tensor of the model (weights, BatchNorm running means and variances) and of
the loss (its learned weights) is the mean of the inputs' (computed in float64, stored in the
inputs' dtype); an integer tensor (BatchNorm's batch counter) is the first input's. SWA proper
would recompute the BatchNorm statistics for the averaged weights; checkpoints of one fine-tuning
run lie close together, and the result is judged by its drift (dslo_train.stream_val) anyway.
The output is an export-ready checkpoint ({"model", "config", "description", "loss"}), not a
point to resume from: it has no optimiser state. The inputs must have the same config and the
same tensors; anything else is refused, naming the file.
"""
from __future__ import annotations

import argparse
import sys
from collections import OrderedDict

import torch


def _load(path: str) -> dict:
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 (torch.load: OSError, RuntimeError, UnpicklingError)
        raise SystemExit(f"{path}: not a readable checkpoint ({e})") from e
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("model"), dict):
        raise SystemExit(f"{path}: not a trainer checkpoint (no 'model' state dict)")
    return ckpt


def _mean(states: list, paths: list, what: str) -> OrderedDict:
    first = states[0]
    for state, path in zip(states[1:], paths[1:]):
        if set(state) != set(first):
            diff = sorted(set(state) ^ set(first))
            raise SystemExit(
                f"{path}: its {what} tensors differ from {paths[0]}'s ({diff[:3]} ...)")
        for name, t in state.items():
            if t.shape != first[name].shape or t.dtype != first[name].dtype:
                raise SystemExit(f"{path}: {what} tensor {name} is {tuple(t.shape)} {t.dtype}, "
                                 f"{paths[0]} has {tuple(first[name].shape)} {first[name].dtype}")
    out = OrderedDict()
    for name, t in first.items():
        if torch.is_floating_point(t):
            total = sum(s[name].to(torch.float64) for s in states)
            out[name] = (total / len(states)).to(t.dtype)
        else:
            out[name] = t.clone()
    return out


def average_checkpoints(paths: list) -> dict:
    """The averaged checkpoint of `paths` (at least two)."""
    if len(paths) < 2:
        raise SystemExit("average: need at least two checkpoints")
    ckpts = [_load(p) for p in paths]
    for ckpt, path in zip(ckpts[1:], paths[1:]):
        if ckpt.get("config") != ckpts[0].get("config"):
            raise SystemExit(f"{path}: its config differs from {paths[0]}'s")
    out = {"model": _mean([c["model"] for c in ckpts], paths, "model"),
           "config": ckpts[0].get("config"),
           "description": "weight average of " + "; ".join(
               f"{p} ({c.get('description', '')})" for p, c in zip(paths, ckpts))}
    losses = [c.get("loss") for c in ckpts]
    if all(isinstance(s, dict) for s in losses):
        out["loss"] = _mean(losses, paths, "loss")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_train.average", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="the averaged checkpoint (.pt)")
    ap.add_argument("checkpoints", nargs="+", help="trainer checkpoints of one run (.pt)")
    args = ap.parse_args(argv)
    torch.save(average_checkpoints(args.checkpoints), args.out)
    print(f"{args.out}: the average of {len(args.checkpoints)} checkpoints")
    return 0


if __name__ == "__main__":
    sys.exit(main())
