"""docs/network.md "Training loss": per level
    |t_gt - t_l|_1 * exp(-s_t) + s_t + |q_gt - q_l|_2 * exp(-s_q) + s_q
with learnable s_t (0.0 at start) and s_q (-2.5), ground-truth quaternions with w >= 0, levels
weighted 1.6 (level 3 and the coarse estimate when computed), 0.8, 0.4, 0.2 (level 0).
"""
from __future__ import annotations

from typing import Dict, Tuple

import torch
from torch import nn

from .geometry import norm_from_d2

LEVEL_WEIGHTS = {"coarse": 1.6, "l3": 1.6, "l2": 0.8, "l1": 0.4, "l0": 0.2}


def canonical_quaternion(q: torch.Tensor) -> torch.Tensor:
    """The sign with w >= 0 (q and -q are the same rotation)."""
    return torch.where(q[..., :1] < 0, -q, q)


class PoseLoss(nn.Module):
    """Holds s_t and s_q (train them with the network's parameters)."""

    def __init__(self, s_t: float = 0.0, s_q: float = -2.5):
        super().__init__()
        self.s_t = nn.Parameter(torch.tensor(float(s_t)))
        self.s_q = nn.Parameter(torch.tensor(float(s_q)))

    def level_loss(self, q: torch.Tensor, t: torch.Tensor, q_gt: torch.Tensor, t_gt: torch.Tensor):
        """Batch mean of one level's loss. q (B, 4), t (B, 3) predicted; q_gt, t_gt ground truth."""
        q_gt = canonical_quaternion(q_gt)
        l_t = (t_gt - t).abs().sum(dim=-1)
        l_q = norm_from_d2(((q_gt - q) ** 2).sum(dim=-1))   # exact; zero gradient at 0
        return (l_t * torch.exp(-self.s_t) + self.s_t + l_q * torch.exp(-self.s_q) + self.s_q).mean()

    def forward(self, poses: Dict[str, Tuple[torch.Tensor, torch.Tensor]], q_gt, t_gt):
        """Weighted sum over the levels present in `poses` (a PairOutput.poses dict)."""
        return sum(LEVEL_WEIGHTS[name] * self.level_loss(q, t, q_gt, t_gt)
                   for name, (q, t) in poses.items())
