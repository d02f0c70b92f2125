"""Start training from a weights file (folded: conv with bias, no BatchNorm), e.g. the shipped
default model, instead of from random weights.

A folded layer computes W x + b. The trainable layer computes BN(W' x) with batch statistics, so
the weights alone do not say what its BatchNorm should hold. unfold_into() sets W' = W and, on a
calibration batch, each BatchNorm at its first use to gamma = sqrt(var_B + eps), beta = mean_B + b
and running statistics (mean_B, var_B) of its own input there: then BN(W x) = W x + b exactly on
that batch in training mode and on any input in eval mode (up to rounding), so the unfolded
network starts as the folded one. Layers are calibrated in the order the forward reaches them, each
after every layer before it is already set, in one forward pass.
"""
from __future__ import annotations

import torch

from dslo_ref.model import DSLO
from dslo_ref.weights import load_folded_model


@torch.no_grad()
def unfold_into(model: DSLO, weights_path: str, calibrate) -> dict:
    """Load the folded file into the unfolded `model` (same config), then run `calibrate()` (a
    forward of the training graph on a batch) to set every BatchNorm. -> {"layers": n calibrated}."""
    folded = load_folded_model(weights_path)
    if folded.cfg != model.cfg:
        raise ValueError(f"{weights_path}: its config differs from the model's (config {folded.cfg})")
    if model.folded:
        raise ValueError("unfold_into needs the trainable (unfolded) model")
    src = dict(folded.named_parameters())
    biases = {}
    for name, p in model.named_parameters():
        if name.endswith(".bn.weight") or name.endswith(".bn.bias"):
            continue
        p.copy_(src[name])
        conv_bias = name[: -len("weight")] + "bias"
        if name.endswith(".conv.weight") and conv_bias in src and conv_bias not in dict(model.named_parameters()):
            biases[name[: -len(".conv.weight")]] = src[conv_bias]
    layers = {n[: -len(".bn")]: m for n, m in model.named_modules() if n.endswith(".bn") and m is not None}
    missing = set(layers) ^ set(biases)
    if missing:
        raise ValueError(f"{weights_path}: folded biases and BatchNorm layers do not match: {sorted(missing)[:4]}")
    done = set()
    hooks = []
    momenta = {}

    def make_hook(name, bn):
        def hook(module, inputs):
            if name in done:
                return None
            x = inputs[0].double()
            mean, var = x.mean(0), x.var(0, unbiased=False)
            module.weight.copy_(torch.sqrt(var + module.eps))
            module.bias.copy_(mean + biases[name].double())
            module.running_mean.copy_(mean)
            module.running_var.copy_(var)
            # The calibration forward must not move the running statistics on (a layer runs
            # again for the chain's other frames and pairs): momentum 0 until it ends.
            momenta[name] = module.momentum
            module.momentum = 0.0
            done.add(name)
            return None
        return hook

    for name, bn in layers.items():
        hooks.append(bn.register_forward_pre_hook(make_hook(name, bn)))
    try:
        calibrate()
    finally:
        for h in hooks:
            h.remove()
        for name, momentum in momenta.items():
            layers[name].momentum = momentum
    if done != set(layers):
        raise ValueError(f"calibration reached {len(done)} of {len(layers)} BatchNorm layers: "
                         f"e.g. {sorted(set(layers) - done)[:3]} never ran (use a chain with the coarse estimate "
                         "and the relay)")
    return {"layers": len(done)}
