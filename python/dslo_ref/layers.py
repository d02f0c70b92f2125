"""The building blocks of DSLO (docs/network.md), channels-last: a point set's features are (B, n, C)
and a grouped set's (B, n, k, C), so every "1x1 convolution" is a Linear over the last dimension.

Module and parameter names mirror docs/layer_graph.md "Tensor naming": an MLP layer `X.i` holds
`conv` (the 1x1 convolution, weight (out, in)) and, in the unfolded (training) form, `bn`; in the
folded (export) form `conv` has a bias and there is no `bn`. The canonical name of a tensor is its
module path with ".conv" removed (see weights.canonical_name).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from .geometry import norm_from_d2
from .selection import gather_points, knn


class MLPLayer(nn.Module):
    """1x1 convolution (no bias) + BatchNorm + ReLU, or, folded, 1x1 convolution with bias + ReLU."""

    def __init__(self, c_in: int, c_out: int, folded: bool):
        super().__init__()
        self.conv = nn.Linear(c_in, c_out, bias=folded)
        self.bn = None if folded else nn.BatchNorm1d(c_out, eps=1e-5, momentum=0.1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(x)
        if self.bn is not None:
            # BatchNorm over every point (and neighbour) of the batch, per channel.
            shape = y.shape
            y = self.bn(y.reshape(-1, shape[-1])).reshape(shape)
        return F.relu(y)


@dataclass
class Part:
    """One block of channels of a grouped MLP input (B, n, k, C_total), described by where it
    comes from, so that a faster forward can apply the first layer to each block where it is
    smallest (the engine's "split first layers"; dslo_train/fast.py):
      pair      x (B, n, k, C): differs per pair;
      point     x (B, n, C): the query point's own, the same for its k pairs;
      gathered  x (B, m, C) and idx (B, n, k): row idx of x, i.e. gather_points(x, idx)."""
    kind: str
    x: torch.Tensor
    idx: Optional[torch.Tensor] = None

    def materialize(self, k: int) -> torch.Tensor:
        if self.kind == "pair":
            return self.x
        if self.kind == "point":
            return expand_k(self.x, k)
        if self.kind == "gathered":
            return gather_points(self.x, self.idx)
        raise ValueError(f"unknown part kind {self.kind!r}")


def pair(x: torch.Tensor) -> Part:
    return Part("pair", x)


def point(x: torch.Tensor) -> Part:
    return Part("point", x)


def gathered(x: torch.Tensor, idx: torch.Tensor) -> Part:
    return Part("gathered", x, idx)


def parts_k(parts: Sequence[Part]) -> int:
    """The neighbour count k of a grouped input: from a pair block or a gathered block's idx."""
    for p in parts:
        if p.kind == "pair":
            return p.x.shape[2]
        if p.kind == "gathered":
            return p.idx.shape[2]
    raise ValueError("a grouped MLP input needs a pair or gathered block")


class MLP(nn.Sequential):
    """docs/network.md "MLP": layers named 0, 1, ..., each followed by ReLU."""

    def __init__(self, c_in: int, widths, folded: bool):
        layers = []
        for w in widths:
            layers.append(MLPLayer(c_in, w, folded))
            c_in = w
        super().__init__(*layers)
        self.c_out = c_in

    def forward_parts(self, parts: Sequence[Part]) -> torch.Tensor:
        """The MLP on the concatenation of `parts` along channels (the definition: build the
        grouped input (B, n, k, C_total), then forward)."""
        k = parts_k(parts)
        return self(torch.cat([p.materialize(k) for p in parts], dim=-1))

    def forward_parts_max(self, parts: Sequence[Part]) -> torch.Tensor:
        """forward_parts, then the maximum over the k neighbours: (B, n, k, C) -> (B, n, C) (a
        faster forward may fuse the last layer with the max; this is the definition)."""
        return self.forward_parts(parts).max(dim=2).values


def geometry_code(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """G = [p (3), q (3), q - p (3), |q - p| (1)] for queries p (B, n, 3) and their grouped
    neighbours q (B, n, k, 3) -> (B, n, k, 10)."""
    p = p.unsqueeze(2).expand_as(q)
    v = q - p
    d2 = (v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]) + v[..., 2] * v[..., 2]
    return torch.cat((p, q, v, norm_from_d2(d2).unsqueeze(-1)), dim=-1)


def expand_k(x: torch.Tensor, k: int) -> torch.Tensor:
    """(B, n, C) -> (B, n, k, C), the query's own feature repeated for every neighbour."""
    return x.unsqueeze(2).expand(x.shape[0], x.shape[1], k, x.shape[2])


class CostVolume(nn.Module):
    """docs/network.md "Attentive cost volume" CV(S, R; k_q, k_s) -> 64 features per source point."""

    def __init__(self, c: int, folded: bool):
        super().__init__()
        self.embed = MLP(10 + 2 * c, [128, 64, 64], folded)
        self.query_geo = MLP(10, [64], folded)
        self.query_attn = MLP(128, [128, 64], folded)
        self.self_geo = MLP(10, [64], folded)
        self.self_attn = MLP(128 + c, [128, 64], folded)

    def forward(self, p, f, q, g, k_query: int, self_idx, trace=None):
        """p (B, n, 3) warped source xyz, f (B, n, C) its features, q (B, m, 3) reference xyz,
        g (B, m, C) its features, self_idx (B, n, k_s): nearest source points on the unwarped
        source (decision 5). Returns CV (B, n, 64)."""
        # Step 1: the k_q nearest reference points of each warped source point.
        query_idx = knn(p, q, k_query)                                   # (B, n, k_q)
        q_j = gather_points(q, query_idx)                               # (B, n, k_q, 3)
        G_ij = geometry_code(p, q_j)                                    # (B, n, k_q, 10)
        # [G_ij, f_i, g_j] (B, n, k_q, 10 + 2C)
        e_ij = self.embed.forward_parts((pair(G_ij), point(f), gathered(g, query_idx)))   # (B, n, k_q, 64)
        a_ij = self.query_attn.forward_parts((pair(self.query_geo(G_ij)), pair(e_ij)))   # [geo, e_ij]
        a_ij = torch.softmax(a_ij, dim=2)                               # over j, per channel
        e_i = (a_ij * e_ij).sum(dim=2)                                  # (B, n, 64)
        # Step 2: aggregate e over the k_s nearest source points (same frame, warped coordinates).
        k_self = self_idx.shape[-1]
        p_k = gather_points(p, self_idx)                                # (B, n, k_s, 3)
        G_ik = geometry_code(p, p_k)
        e_k = gather_points(e_i, self_idx)                              # (B, n, k_s, 64)
        b_ik = self.self_attn.forward_parts((pair(self.self_geo(G_ik)), point(f), gathered(e_i, self_idx)))
        b_ik = torch.softmax(b_ik, dim=2)                               # over k, per channel
        cv = (b_ik * e_k).sum(dim=2)                                    # (B, n, 64)
        if trace is not None:
            trace["query_idx"] = query_idx
            trace["embedding"] = e_i
        return cv


class SetUpconv(nn.Module):
    """docs/network.md "Set upconv": per pair [h_k, x_k - x_i] -> MLP [128, 64], max over k,
    concat F_l(i), MLP [64]."""

    def __init__(self, c_level: int, folded: bool):
        super().__init__()
        self.pair = MLP(64 + 3, [128, 64], folded)
        self.point = MLP(64 + c_level, [64], folded)

    def forward(self, h_coarse, xyz_coarse, xyz_fine, f_fine, idx):
        """h_coarse (B, n1, 64) on xyz_coarse (B, n1, 3); xyz_fine (B, n, 3), f_fine (B, n, C_l);
        idx (B, n, k): nearest coarse points of each fine point (unwarped, decision 6)."""
        dx = gather_points(xyz_coarse, idx) - xyz_fine.unsqueeze(2)     # x_k - x_i
        # [h_k, x_k - x_i] (B, n, k, 64 + 3)
        pooled = self.pair.forward_parts_max((gathered(h_coarse, idx), pair(dx)))
        return self.point(torch.cat((pooled, f_fine), dim=-1))


class UpLevel(nn.Module):
    """Separate set upconvs for the embedding (CE) and mask (CM) paths, one neighbour search."""

    def __init__(self, c_level: int, folded: bool):
        super().__init__()
        self.embedding = SetUpconv(c_level, folded)
        self.mask = SetUpconv(c_level, folded)


class PoseHead(nn.Module):
    """docs/network.md "Pose head": w = softmax_points(M), s = sum w*E, h = Linear 64->256,
    q = normalize(Linear 256->4 (h)), t = Linear 256->3 (h); dropout 0.5 on h in training."""

    def __init__(self):
        super().__init__()
        self.hidden = nn.Linear(64, 256)
        self.rotation = nn.Linear(256, 4)
        self.translation = nn.Linear(256, 3)
        self.dropout = nn.Dropout(0.5)
        self.reset_output()

    def reset_output(self, scale: float = 1e-3):
        """Recommended initialisation: q bias (1, 0, 0, 0) and small output weights, so an
        untrained net predicts near-identity motion."""
        with torch.no_grad():
            nn.init.uniform_(self.rotation.weight, -scale, scale)
            nn.init.uniform_(self.translation.weight, -scale, scale)
            self.rotation.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))
            self.translation.bias.zero_()

    def forward(self, E, M):
        """E, M (B, n, 64) -> raw residual (q_d (B, 4) unit, t_d (B, 3))."""
        w = torch.softmax(M, dim=1)                                     # over points, per channel
        s = (w * E).sum(dim=1)                                          # (B, 64)
        h = self.dropout(self.hidden(s))
        q = self.rotation(h)
        w_, x_, y_, z_ = q.unbind(-1)
        q = q / torch.sqrt((w_ * w_ + x_ * x_) + (y_ * y_ + z_ * z_)).unsqueeze(-1)
        return q, self.translation(h)


class RelayPath(nn.Module):
    """One path of the motion information relay: max_k Linear64(MLP[64]([state_k, x_k - p_i]))."""

    def __init__(self, folded: bool):
        super().__init__()
        self.mlp = MLP(64 + 3, [64], folded)
        self.out = nn.Linear(64, 64)

    def forward(self, state, idx, dx):
        """state (B, m, 64) on the reference's level 3, idx (B, n, K) its relay_k nearest points
        of each warped source point, dx (B, n, K, 3) = x_k - p_i."""
        return self.out(self.mlp.forward_parts((gathered(state, idx), pair(dx)))).max(dim=2).values


class Relay(nn.Module):
    def __init__(self, folded: bool):
        super().__init__()
        self.cell = RelayPath(folded)
        self.hidden = RelayPath(folded)


class PeepholeLSTM(nn.Module):
    """docs/network.md "Peephole LSTM" (hidden 64), gates as in layer_graph.md."""

    def __init__(self, c_x: int = 192):
        super().__init__()
        self.forget = nn.Linear(128 + c_x, 64)
        self.input = nn.Linear(128 + c_x, 64)
        self.candidate = nn.Linear(64 + c_x, 64)
        self.output = nn.Linear(128 + c_x, 64)

    def forward(self, c_prev, E_prev, x):
        f = torch.sigmoid(self.forget(torch.cat((c_prev, E_prev, x), dim=-1)))
        i = torch.sigmoid(self.input(torch.cat((c_prev, E_prev, x), dim=-1)))
        c_tilde = torch.tanh(self.candidate(torch.cat((E_prev, x), dim=-1)))
        c = f * c_prev + i * c_tilde
        o = torch.sigmoid(self.output(torch.cat((c, E_prev, x), dim=-1)))
        return c, o * torch.tanh(c)


class GRULevel(nn.Module):
    """docs/network.md "Gated hierarchical pose refinement": z, r gates and candidate on [CE, x]."""

    def __init__(self, c_level: int):
        super().__init__()
        c_in = 64 + 64 + c_level
        self.update = nn.Linear(c_in, 64)
        self.reset = nn.Linear(c_in, 64)
        self.candidate = nn.Linear(c_in, 64)

    def forward(self, CE, x):
        z = torch.sigmoid(self.update(torch.cat((CE, x), dim=-1)))
        r = torch.sigmoid(self.reset(torch.cat((CE, x), dim=-1)))
        E_tilde = torch.tanh(self.candidate(torch.cat((r * CE, x), dim=-1)))
        return (1 - z) * CE + z * E_tilde


class Coarse(nn.Module):
    """The coarse estimate's set abstraction onto level-3 centroids and its mask."""

    def __init__(self, folded: bool):
        super().__init__()
        self.sa = MLP(3 + 64, [128, 64, 64], folded)
        self.mask = MLP(128 + 64, [128, 64], folded)


class PyramidLevel(nn.Module):
    def __init__(self, c_in: int, widths, folded: bool):
        super().__init__()
        self.mlp = MLP(3 + c_in, widths, folded)
