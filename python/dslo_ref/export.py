"""Exporter: a training checkpoint, or a seeded untrained model, to a weights file.

    python -m dslo_ref.export CHECKPOINT OUT.safetensors [--description TEXT]
    python -m dslo_ref.export --random --seed S [--config small|full] OUT.safetensors

A checkpoint is a torch.save'd dict {"model": state_dict of an unfolded dslo_ref.model.DSLO,
"config": model config dict, "description": provenance text (optional)}; see save_checkpoint.
A bare state_dict is accepted with --config. BatchNorm is folded (decision 11) on export.
"""
from __future__ import annotations

import argparse
import math
import sys

import torch

from .config import get_config
from .model import DSLO
from .weights import fold_batchnorm, write_weights


def save_checkpoint(path: str, model: DSLO, description: str = "", **extra) -> None:
    """What the exporter reads: the unfolded state_dict, the config and provenance."""
    torch.save({"model": model.state_dict(), "config": model.cfg, "description": description,
                **extra}, path)


def randomize(model: DSLO, seed: int) -> DSLO:
    """Deterministic untrained weights from torch.Generator(seed), independent of PyTorch's
    default initialisers: visited in sorted parameter-name order, weights ~ U(+-sqrt(3 / in))
    (unit-variance outputs for unit-variance inputs), biases ~ U(+-0.1), and non-trivial
    BatchNorm statistics (gamma ~ U(0.5, 1.5), beta ~ U(-0.2, 0.2), running mean ~ U(-0.3, 0.3),
    running var ~ U(0.5, 2.0)) so the fold is exercised. Pose heads then get their recommended
    initialisation re-drawn from the same generator: q bias (1, 0, 0, 0), output weights
    ~ U(+-1e-3), translation bias 0."""
    gen = torch.Generator().manual_seed(seed)

    def uniform(t, lo, hi):
        t.copy_(torch.rand(t.shape, generator=gen, dtype=torch.float64).mul(hi - lo).add(lo))

    with torch.no_grad():
        entries = dict(model.named_parameters())
        entries.update({n: b for n, b in model.named_buffers() if "running" in n})
        for name in sorted(entries):
            t = entries[name]
            if ".bn." in name:
                lo, hi = {"weight": (0.5, 1.5), "bias": (-0.2, 0.2), "running_mean": (-0.3, 0.3),
                          "running_var": (0.5, 2.0)}[name.rsplit(".", 1)[1]]
                uniform(t, lo, hi)
            elif name.endswith("weight"):
                bound = math.sqrt(3.0 / t.shape[1])
                uniform(t, -bound, bound)
            else:
                uniform(t, -0.1, 0.1)
        for head in model.head.values():
            uniform(head.rotation.weight, -1e-3, 1e-3)
            uniform(head.translation.weight, -1e-3, 1e-3)
            head.rotation.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))
            head.translation.bias.zero_()
    return model


def random_model(seed: int, config: str = "full") -> DSLO:
    return randomize(DSLO(get_config(config)), seed).eval()


def export_random(out: str, seed: int, config: str = "full") -> DSLO:
    model = random_model(seed, config)
    write_weights(out, fold_batchnorm(model), model.cfg,
                  f"untrained: dslo_ref.export --random --seed {seed} --config {config}")
    return model


def load_checkpoint(checkpoint: str, config: str = None):
    """-> (DSLO in eval mode, its config, the checkpoint's description) from a trainer checkpoint
    (or a bare state dict, with config naming its config)."""
    ckpt = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if isinstance(ckpt, dict) and "model" in ckpt:
        state, cfg = ckpt["model"], ckpt.get("config")
        text = ckpt.get("description", "")
    else:
        state, cfg, text = ckpt, None, ""
    if config is not None:
        cfg = get_config(config)
    if cfg is None:
        raise SystemExit(f"{checkpoint}: no config in the checkpoint; pass --config")
    model = DSLO(cfg)
    model.load_state_dict(state, strict=True)
    return model.eval(), cfg, text


def export_checkpoint(checkpoint: str, out: str, config: str = None, description: str = None):
    model, cfg, text = load_checkpoint(checkpoint, config)
    write_weights(out, fold_batchnorm(model), cfg, description if description is not None
                  else (text or f"exported from {checkpoint}"))
    return model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_ref.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", help="CHECKPOINT OUT, or OUT with --random")
    ap.add_argument("--random", action="store_true", help="a seeded untrained model")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", choices=("small", "full"), default=None)
    ap.add_argument("--description", default=None, help="provenance text for the file")
    args = ap.parse_args(argv)
    if args.random:
        if len(args.paths) != 1:
            ap.error("--random takes exactly one path: OUT.safetensors")
        export_random(args.paths[0], args.seed, args.config or "full")
    else:
        if len(args.paths) != 2:
            ap.error("give CHECKPOINT OUT.safetensors")
        export_checkpoint(args.paths[0], args.paths[1], args.config, args.description)
    return 0


if __name__ == "__main__":
    sys.exit(main())
