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

import math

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


@torch.no_grad()
def equilibrium_loss_weights(loss_fn, total_loss) -> dict:
    """Set the loss's learned weights s_t, s_q (dslo_ref.loss.PoseLoss) to the values that minimise
    the loss for the network as it is, measured on a batch. -> {"s_t", "s_q", "A", "C", "B"}.

    Why: a file holds the network, not s_t and s_q, so a run started from it would begin at
    PoseLoss's initial values (0, -2.5), meant for random weights. At Adam's step size (~lr a
    step) they then barely move in a fine-tune (1e-4 a step: 0.05 in 500 steps), so the fine-tune
    weighs translation against rotation as those initial values do, not as the run that made
    the file ended (which had time to settle them).

    The loss is linear in exp(-s) and s: L(s_t, s_q) = A exp(-s_t) + B s_t + C exp(-s_q) + B s_q,
    A and C the level-weighted sums of the batch-mean translation and rotation errors, B the sum
    of the level weights (every level term adds s_t and s_q with the same weight). Its minimum
    in s is s_t = log(A / B), s_q = log(C / B). `total_loss()` (the training graph's summed loss
    on a fixed batch, deterministic: eval mode) is read at (0, 0), (1, 0) and (0, 1), which
    gives A, B and C; the loss's own code is the only definition used."""
    saved = (loss_fn.s_t.item(), loss_fn.s_q.item())

    def at(s_t: float, s_q: float) -> float:
        loss_fn.s_t.fill_(s_t)
        loss_fn.s_q.fill_(s_q)
        return float(total_loss())

    try:
        l00, l10, l01 = at(0.0, 0.0), at(1.0, 0.0), at(0.0, 1.0)
    finally:
        loss_fn.s_t.fill_(saved[0])
        loss_fn.s_q.fill_(saved[1])
    shrink = math.exp(-1.0) - 1.0              # exp(-1) - exp(0)
    a_minus_c = (l10 - l01) / shrink
    a, c = (l00 + a_minus_c) / 2, (l00 - a_minus_c) / 2
    b = (l10 - l00) - a * shrink
    if not (a > 0 and c > 0 and b > 0):
        raise ValueError(f"equilibrium_loss_weights: the loss is not of the expected form on this batch "
                         f"(A = {a:.6g}, C = {c:.6g}, B = {b:.6g})")
    s_t, s_q = math.log(a / b), math.log(c / b)
    loss_fn.s_t.fill_(s_t)
    loss_fn.s_q.fill_(s_q)
    return {"s_t": s_t, "s_q": s_q, "A": a, "C": c, "B": b}
