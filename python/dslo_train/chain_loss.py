"""A loss term on a chain's accumulated rotation error, for the bias the per-pair loss hardly sees.

The shipped model's frame-to-frame rotation error has a spread of ~0.15 deg and a bias of
~0.005-0.03 deg a frame (models/MODEL_CARD.md, "Where the drift comes from"): the bias is what
drifts, but in the per-pair loss of docs/network.md ("Training loss") it is a few per cent of the
error, so fine-tunes have moved it freely while the loss improved. Over a chain's K stream pairs
a bias adds up K times and the spread only sqrt(K) times, so the chain's accumulated error
weighs the bias sqrt(K) times more against the spread than one pair does.

    chain_rotation_loss = mean over the batch of | sum_j vec(conj(q_gt_j) q_j) |

vec(e) is the vector part of the pair's error quaternion (w >= 0), half its axis-angle to first
order; the sum is the chain's accumulated error to first order (the pairs' frames turn by a few
degrees over a chain). `python -m dslo_train --chain-rotation-weight W` adds W times this, scaled
like the rotation terms by exp(-s_q) (detached: the term does not move s_q's balance), to the
reference's loss; W = 0 (the default) is the reference's loss alone. A training recipe, not a
change of the network.
"""
from __future__ import annotations

import torch

from dslo_ref.geometry import norm_from_d2, quat_conjugate, quat_mul
from dslo_ref.loss import canonical_quaternion


def chain_rotation_error(q_est: list, q_gt: torch.Tensor) -> torch.Tensor:
    """q_est: the chain's stream pairs' level-0 rotations, K tensors (B, 4); q_gt (B, >= K, 4) in
    the same order. -> (B, 3): sum over the pairs of vec(conj(q_gt_j) q_j), each with w >= 0."""
    total = None
    for j, q in enumerate(q_est):
        err = canonical_quaternion(quat_mul(quat_conjugate(canonical_quaternion(q_gt[:, j])), q))
        total = err[..., 1:] if total is None else total + err[..., 1:]
    return total


def chain_rotation_loss(q_est: list, q_gt: torch.Tensor) -> torch.Tensor:
    """Batch mean of |chain_rotation_error| (a zero gradient at an exact chain)."""
    e = chain_rotation_error(q_est, q_gt)
    return norm_from_d2((e * e).sum(dim=-1)).mean()
