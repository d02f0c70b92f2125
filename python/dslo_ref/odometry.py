"""The sequence forward: one scan in, one pose out, holding across frames exactly the state the
C++ dslo::Odometry holds (layer_graph.md decisions 9 and 10): the previous frame's pyramid (or its
preprocessed points when reuse_pyramid is off), the previous pair's level-0 pose, the LSTM state
(c, E3) on the previous frame's level-3 points, the frame index since the last reset (it seeds
the sampling) and the global pose.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np
import torch

from .geometry import quat_to_matrix
from .model import DSLO, FramePyramid, Pose
from .preprocess import preprocess


@dataclass
class StreamOptions:
    """docs/network.md "Switches"."""
    reuse_pyramid: bool = True     # off: recompute the reference pyramid every pair
    sequential_init: bool = True   # off: coarse estimate every pair
    temporal: bool = True          # off: c' = E' = 0 every pair
    relay: str = "learned"         # or "nearest"


@dataclass
class StreamResult:
    status: str                    # "ok", "first_frame" or "empty_frame"
    init: str = "none"             # "none", "coarse" or "sequential"
    T_prev_cur: np.ndarray = field(default_factory=lambda: np.eye(4))   # float64 4x4
    T_world_cur: np.ndarray = field(default_factory=lambda: np.eye(4))  # float64 4x4
    poses: Dict[str, Pose] = field(default_factory=dict)                # per level, (1, 4), (1, 3)
    points_kept: int = 0


def pose_matrix64(q: torch.Tensor, t: torch.Tensor) -> np.ndarray:
    """4x4 float64 of a (1, 4), (1, 3) float32 pose: q and t are widened to float64 and the
    rotation is the layer graph's formula evaluated in float64 (decision 10)."""
    q64 = q.detach().cpu().reshape(1, 4).double()
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(q64)[0].numpy()
    T[:3, 3] = t.detach().cpu().reshape(3).double().numpy()
    return T


class ReferenceOdometry:
    """Batch size 1, eval mode, no gradients: the reference for the C++ stream."""

    def __init__(self, model: DSLO, Tr: np.ndarray, options: Optional[StreamOptions] = None):
        self.model = model.eval()
        self.Tr = np.asarray(Tr, dtype=np.float64).reshape(3, 4)
        self.options = options or StreamOptions()
        if self.options.relay not in ("learned", "nearest"):
            raise ValueError(f"relay must be 'learned' or 'nearest', got {self.options.relay!r}")
        self.reset()

    def reset(self) -> None:
        self.frame_index = 0                  # frames since the last reset (seeds the sampling)
        self.prev_pyramid: Optional[FramePyramid] = None
        self.prev_points: Optional[torch.Tensor] = None
        self.prev_pose: Optional[Pose] = None  # previous pair's level-0 pose
        self.state = None                      # previous pair's (c, E3)
        self.T_world_prev = np.eye(4)

    @torch.no_grad()
    def push(self, scan: np.ndarray, trace: Optional[dict] = None) -> StreamResult:
        cfg = self.model.cfg
        try:
            points_cam, kept = preprocess(scan, self.Tr, cfg, self.frame_index)
        except ValueError:
            return StreamResult("empty_frame")  # the stream's state is left as it was
        device = next(self.model.parameters()).device
        points = torch.from_numpy(points_cam).unsqueeze(0).to(device)      # (1, N, 3)
        if trace is not None:
            trace["preprocessed"] = points[0]
        src = self.model.build_pyramid(points, trace)
        if self.prev_points is None:
            # First frame after a reset: it only fills the cache; P_0 = I.
            self._advance(src, points)
            return StreamResult("first_frame", points_kept=kept)
        ref = self.prev_pyramid if self.options.reuse_pyramid else self.model.build_pyramid(
            self.prev_points)
        sequential = self.options.sequential_init and self.prev_pose is not None
        init = self.prev_pose if sequential else None
        state = self.state if self.options.temporal else None
        out = self.model.forward_pair(src, ref, init=init, state=state,
                                      relay=self.options.relay, trace=trace)
        T_prev_cur = pose_matrix64(*out.pose)
        T_world_cur = self.T_world_prev @ T_prev_cur
        self.prev_pose = out.pose
        self.state = out.state
        self.T_world_prev = T_world_cur
        self._advance(src, points)
        return StreamResult("ok", "sequential" if sequential else "coarse", T_prev_cur,
                            T_world_cur, out.poses, kept)

    def _advance(self, src: FramePyramid, points: torch.Tensor) -> None:
        self.frame_index += 1
        self.prev_points = points
        # Without reuse only the points are kept; the pyramid is recomputed on the next pair.
        self.prev_pyramid = src if self.options.reuse_pyramid else None
