"""The DSLO network (docs/network.md), batched (B, N, 3), exactly per docs/layer_graph.md.

- `DSLO.build_pyramid(points)` builds a frame's feature pyramid (computed once per frame, reused by the
  two pairs the frame takes part in).
- `DSLO.forward_pair(src, ref, init=None, state=None)` is the pair forward used by training and by
  the stream: `init=None` runs the coarse estimate, `state=None` means c' = E' = 0 (first pair).
  It returns every level's pose and the LSTM state for the next pair.
- `DSLO.forward(points_src, points_ref, ...)` is the same from raw (B, N, 3) point sets.

Frames: the source S is frame t, the reference R is frame t-1; a pose (q, t) maps S into R.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import torch
from torch import nn

from .config import get_config, validate_config
from .geometry import compose_residual, identity_pose, warp
from .layers import (Coarse, CostVolume, GRULevel, MLP, PeepholeLSTM, PoseHead, PyramidLevel,
                     Relay, UpLevel, gathered, pair)
from .selection import farthest_point_sample, gather_points, group, knn

FEATURE_WIDTHS = (16, 32, 64, 128)   # C_0..C_3
LEVEL_MLPS = ([8, 8, 16], [16, 16, 32], [32, 32, 64], [64, 64, 128])
Pose = Tuple[torch.Tensor, torch.Tensor]   # (q (B, 4), t (B, 3))


@dataclass
class FramePyramid:
    """One frame's pyramid. Level l has xyz[l] (B, n_l, 3), features[l] (B, n_l, C_l), the FPS
    indices fps_idx[l] (B, n_l) into level l-1 (level -1 = `points`), and the grouping
    group_idx[l] (B, n_l, k_l) into level l-1. `cache` keeps the frame's own neighbourhoods
    (weight-independent index tensors), filled on first use."""
    points: torch.Tensor
    xyz: List[torch.Tensor]
    features: List[torch.Tensor]
    fps_idx: List[torch.Tensor]
    group_idx: List[torch.Tensor]
    cache: Dict[str, torch.Tensor] = field(default_factory=dict)


@dataclass
class PairOutput:
    """poses: "coarse" (when computed), "l3", "l2", "l1", "l0", each (q (B, 4), t (B, 3)) in the
    reference frame; pose = poses["l0"]; state = (c, E3), each (B, n_3, 64), on the source's
    level-3 points (the next pair's reference)."""
    poses: Dict[str, Pose]
    state: Tuple[torch.Tensor, torch.Tensor]

    @property
    def pose(self) -> Pose:
        return self.poses["l0"]


class DSLO(nn.Module):
    """folded=False: MLP layers are conv (no bias) + BatchNorm (training form).
    folded=True: conv with bias, no BatchNorm (what the weights file and the engine hold)."""

    def __init__(self, cfg: Optional[dict] = None, folded: bool = False):
        super().__init__()
        self.cfg = get_config("full") if cfg is None else cfg
        validate_config(self.cfg)
        self.folded = folded
        c_in = [3] + list(FEATURE_WIDTHS[:3])   # level 0 groups [x_j - x_c, x_j]: 3 + 3 = 6
        self.pyramid = nn.ModuleDict(
            {f"l{l}": PyramidLevel(c_in[l], LEVEL_MLPS[l], folded) for l in range(4)})
        self.cv = nn.ModuleDict({"coarse": CostVolume(64, folded)})
        for l in (3, 2, 1, 0):
            self.cv[f"l{l}"] = CostVolume(FEATURE_WIDTHS[l], folded)
        self.coarse = Coarse(folded)
        self.relay = Relay(folded)
        self.lstm = PeepholeLSTM(64 + FEATURE_WIDTHS[3])
        self.mask = nn.ModuleDict({"l3": MLP(64 + FEATURE_WIDTHS[3], [128, 64], folded)})
        self.up = nn.ModuleDict()
        self.gru = nn.ModuleDict()
        for l in (2, 1, 0):
            c = FEATURE_WIDTHS[l]
            self.up[f"l{l}"] = UpLevel(c, folded)
            self.gru[f"l{l}"] = GRULevel(c)
            self.mask[f"l{l}"] = MLP(64 + c + 64, [128, 64], folded)
        self.head = nn.ModuleDict({h: PoseHead() for h in ("coarse", "l3", "l2", "l1", "l0")})

    # ---------------------------------------------------------------- neighbourhood caches
    def _cached(self, pyr: FramePyramid, key: str, fn):
        if key not in pyr.cache:
            pyr.cache[key] = fn()
        return pyr.cache[key]

    def self_idx(self, pyr: FramePyramid, level: int, k: int) -> torch.Tensor:
        """k nearest points of level `level` of the same frame, unwarped (decision 5)."""
        return self._cached(pyr, f"self.l{level}.k{k}",
                            lambda: knn(pyr.xyz[level], pyr.xyz[level], k))

    def upconv_idx(self, pyr: FramePyramid, level: int) -> torch.Tensor:
        """upconv_k nearest level-(l+1) points of every level-l point, unwarped (decision 6)."""
        k = self.cfg["upconv_k"]
        return self._cached(pyr, f"up.l{level}",
                            lambda: knn(pyr.xyz[level], pyr.xyz[level + 1], k))

    def coarse_sa_idx(self, pyr: FramePyramid) -> torch.Tensor:
        """Decision 12: pyramid level 3's own groups when they are the same kNN search."""
        k = self.cfg["coarse_sa_k"]
        lv3 = self.cfg["levels"][3]
        if lv3["grouping"] == "knn" and lv3["k"] == k:
            return pyr.group_idx[3]
        return self._cached(pyr, "coarse_sa", lambda: knn(pyr.xyz[3], pyr.xyz[2], k))

    # ---------------------------------------------------------------- point feature pyramid
    def build_pyramid(self, points: torch.Tensor, trace: Optional[dict] = None) -> FramePyramid:
        """docs/network.md "Point feature pyramid": set abstraction over FPS centroids, per pair
        [x_j - x_c, f_j] (level 0: [x_j - x_c, x_j]), MLP, max over j. points (B, N, 3)."""
        xyz_in, f_in = points, None
        pyr = FramePyramid(points, [], [], [], [])
        for l, lv in enumerate(self.cfg["levels"]):
            fps = farthest_point_sample(xyz_in, lv["points"])              # (B, n_l)
            centroids = gather_points(xyz_in, fps)                           # (B, n_l, 3)
            gidx = group(xyz_in, centroids, lv["k"], lv["grouping"], lv["radius"])
            x_j = gather_points(xyz_in, gidx)                                # (B, n_l, k, 3)
            rel = x_j - centroids.unsqueeze(2)                               # x_j - x_c
            # [x_j - x_c, f_j] with f_j = x_j at level 0
            f_j = gathered(xyz_in if f_in is None else f_in, gidx)
            feats = self.pyramid[f"l{l}"].mlp.forward_parts_max((pair(rel), f_j))
            pyr.xyz.append(centroids)
            pyr.features.append(feats)
            pyr.fps_idx.append(fps)
            pyr.group_idx.append(gidx)
            if trace is not None:
                trace[f"pyramid.l{l}.xyz"] = centroids
                trace[f"pyramid.l{l}.features"] = feats
                trace[f"pyramid.l{l}.fps_idx"] = fps
                trace[f"pyramid.l{l}.group_idx"] = gidx
            xyz_in, f_in = centroids, feats
        return pyr

    # ---------------------------------------------------------------- pair forward
    def _cost_volume(self, name, src, ref, level, p_warped, k_cfg, trace):
        sub = {} if trace is not None else None
        cv = self.cv[name](p_warped, src.features[level], ref.xyz[level], ref.features[level],
                           k_cfg["k_query"], self.self_idx(src, level, k_cfg["k_self"]), sub)
        if trace is not None:
            trace[f"cv.{name}"] = cv
            trace[f"cv.{name}.query_idx"] = sub["query_idx"]
            trace[f"cv.{name}.self_idx"] = self.self_idx(src, level, k_cfg["k_self"])
            trace[f"cv.{name}.embedding"] = sub["embedding"]
        return cv

    def coarse_estimate(self, src: FramePyramid, ref: FramePyramid, trace=None):
        """docs/network.md "Initial pose", first pair: CV2 on the unwarped level 2, set abstraction
        onto the level-3 centroids, mask, head; the residual composes over identity."""
        cv2 = self._cost_volume("coarse", src, ref, 2, src.xyz[2], self.cfg["coarse_cv"], trace)
        idx = self.coarse_sa_idx(src)                                        # (B, n_3, k)
        rel = gather_points(src.xyz[2], idx) - src.xyz[3].unsqueeze(2)       # x_j - x_c
        E_c = self.coarse.sa.forward_parts_max((pair(rel), gathered(cv2, idx)))
        M_c = self.coarse.mask(torch.cat((src.features[3], E_c), dim=-1))
        q_d, t_d = self.head["coarse"](E_c, M_c)
        q_i, t_i = identity_pose(q_d.shape[0], q_d.dtype, q_d.device)
        pose = compose_residual(q_d, t_d, q_i, t_i)
        if trace is not None:
            trace["coarse.embedding"] = E_c
            trace["coarse.mask"] = M_c
            trace["coarse.sa_idx"] = idx
        return pose

    def relay_state(self, state, ref: FramePyramid, p3: torch.Tensor, relay: str, trace=None):
        """docs/network.md "Motion information relay" (decision 7): the previous pair's state lives on
        R's level-3 points; every warped source point p_i gathers it from its relay_k nearest."""
        c_prev, E_prev = state
        idx = knn(p3, ref.xyz[3], self.cfg["relay_k"])                      # (B, n_3, K)
        if trace is not None:
            trace["relay.idx"] = idx
        if relay == "nearest":
            first = idx[..., 0]
            return gather_points(c_prev, first), gather_points(E_prev, first)
        if relay != "learned":
            raise ValueError(f"relay must be 'learned' or 'nearest', got {relay!r}")
        dx = gather_points(ref.xyz[3], idx) - p3.unsqueeze(2)               # x_k - p_i
        c_r = self.relay.cell(c_prev, idx, dx)
        E_r = self.relay.hidden(E_prev, idx, dx)
        return c_r, E_r

    def forward_pair(self, src: FramePyramid, ref: FramePyramid, init: Optional[Pose] = None,
                     state=None, relay: str = "learned", trace: Optional[dict] = None) -> PairOutput:
        """One pair (S = frame t, R = frame t-1). init: (q0, t0) from sequential initialisation,
        or None for the coarse estimate. state: the previous pair's (c, E3) on R's level 3, or
        None for c' = E' = 0 (first pair, or temporal off)."""
        poses: Dict[str, Pose] = {}
        if init is None:
            init = self.coarse_estimate(src, ref, trace)
            poses["coarse"] = init
        q_c, t_c = init
        F3 = src.features[3]
        # Level 3: refinement of (q0, t0), the relayed LSTM state, mask and head.
        p3 = warp(src.xyz[3], q_c, t_c)
        re3 = self._cost_volume("l3", src, ref, 3, p3, self.cfg["refine_cv"], trace)
        x = torch.cat((re3, F3), dim=-1)                                     # (B, n_3, 192)
        if state is None:
            c_r = E_r = torch.zeros_like(re3)
        else:
            c_r, E_r = self.relay_state(state, ref, p3, relay, trace)
        c, E = self.lstm(c_r, E_r, x)
        M = self.mask["l3"](torch.cat((E, F3), dim=-1))
        q_d, t_d = self.head["l3"](E, M)
        q_c, t_c = compose_residual(q_d, t_d, q_c, t_c)
        poses["l3"] = (q_c, t_c)
        if trace is not None:
            trace.update({"warped.l3": p3, "relay.cell": c_r, "relay.hidden": E_r,
                          "lstm.cell": c, "lstm.hidden": E, "mask.l3": M})
        state_out = (c, E)
        # Levels 2, 1, 0: gated hierarchical refinement.
        for l in (2, 1, 0):
            name = f"l{l}"
            F_l = src.features[l]
            p = warp(src.xyz[l], q_c, t_c)
            re = self._cost_volume(name, src, ref, l, p, self.cfg["refine_cv"], trace)
            uidx = self.upconv_idx(src, l)
            up = self.up[name]
            CE = up.embedding(E, src.xyz[l + 1], src.xyz[l], F_l, uidx)
            CM = up.mask(M, src.xyz[l + 1], src.xyz[l], F_l, uidx)
            E = self.gru[name](CE, torch.cat((re, F_l), dim=-1))
            M = self.mask[name](torch.cat((E, F_l, CM), dim=-1))
            q_d, t_d = self.head[name](E, M)
            q_c, t_c = compose_residual(q_d, t_d, q_c, t_c)
            poses[name] = (q_c, t_c)
            if trace is not None:
                trace.update({f"warped.{name}": p, f"up.{name}.idx": uidx,
                              f"up.{name}.embedding": CE, f"up.{name}.mask": CM,
                              f"gru.{name}": E, f"mask.{name}": M})
        if trace is not None:
            for k, (q, t) in poses.items():
                trace[f"pose.{k}.q"] = q
                trace[f"pose.{k}.t"] = t
        return PairOutput(poses, state_out)

    def forward(self, points_src, points_ref, init=None, state=None, relay="learned"):
        """Pair forward from raw point sets (B, N, 3): builds both pyramids, then forward_pair."""
        return self.forward_pair(self.build_pyramid(points_src), self.build_pyramid(points_ref),
                                 init, state, relay)
