"""An exponential moving average of the model's weights, kept while it trains (`--ema DECAY`).

Why: the shipped model's drift is mostly a bias a frame that moves by ~0.01 deg from one
checkpoint of a run to the next while the loss hardly changes (models/MODEL_CARD.md, "Where the
drift comes from"), and the mean of a few checkpoints of one run (dslo_train.average) drifted
less than any of them. The moving average is that mean taken over every step instead of over a
few snapshots: after each optimizer step

    ema = decay * ema + (1 - decay) * weights

for every floating-point tensor of the model's state (parameters and BatchNorm running
statistics, as dslo_train.average does; integer buffers, BatchNorm's batch counter, are copied).
With decay d a step's weight falls to 1/e after 1 / (1 - d) steps (0.998: 500). The average starts
from the weights it is created with (a resumed run without one starts it from the checkpoint).
It is kept in float32 beside the model; under DistributedDataParallel every process holds the
same weights after a step, so each keeps the same average.
"""
from __future__ import annotations

import contextlib

import torch
from torch import nn


class WeightEMA:
    def __init__(self, model: nn.Module, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"--ema: the decay must lie in (0, 1), got {decay}")
        self.decay = decay
        self.steps = 0
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        for name, value in model.state_dict().items():
            shadow = self.shadow[name]
            if torch.is_floating_point(value):
                shadow.mul_(self.decay).add_(value.detach(), alpha=1.0 - self.decay)
            else:
                shadow.copy_(value)
        self.steps += 1

    def describe(self) -> str:
        """What a checkpoint's description says of the average."""
        return f", weight average (--ema {self.decay}) over {self.steps} steps"

    def state_dict(self) -> dict:
        return {"decay": self.decay, "steps": self.steps, "shadow": self.shadow}

    def load_state_dict(self, state: dict) -> None:
        if set(state["shadow"]) != set(self.shadow):
            raise ValueError("the checkpoint's weight average has other tensors than the model")
        for name, value in state["shadow"].items():
            self.shadow[name].copy_(value)
        self.steps = int(state["steps"])
        # The decay is the run's argument, not the checkpoint's: a resumed run may change it.

    @contextlib.contextmanager
    def swapped_in(self, model: nn.Module):
        """The averaged weights in `model` for the duration (validation, export), then its own."""
        own = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.shadow)
        try:
            yield model
        finally:
            model.load_state_dict(own)
