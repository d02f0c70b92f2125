"""The sequence forward: one scan in, one pose out, holding across frames exactly the state the
C++ dslo::Odometry holds (layer_graph.md decisions 9 and 10, amendment A11): the previous frame's
pyramid (or its preprocessed points when reuse_pyramid is off), the previous pair's level-0 pose
and its interval, the LSTM state (c, E3) on the previous frame's level-3 points, the frame index
since the last reset (it seeds the sampling), the reference frame's timestamp and the global pose.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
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
    scale_init: bool = True        # layer_graph.md A11: the start scaled when a frame is missing
    frame_interval: float = 0.1    # [s] a frame, when the timestamps do not increase


@dataclass
class StreamResult:
    status: str                    # "ok", "first_frame" or "empty_frame"
    init: str = "none"             # "none", "coarse", "sequential" or "sequential_scaled"
    T_prev_cur: np.ndarray = field(default_factory=lambda: np.eye(4))   # float64 4x4
    T_world_cur: np.ndarray = field(default_factory=lambda: np.eye(4))  # float64 4x4
    poses: Dict[str, Pose] = field(default_factory=dict)                # per level, (1, 4), (1, 3)
    points_kept: int = 0


def scale_motion(q: torch.Tensor, t: torch.Tensor, ratio: float) -> Pose:
    """layer_graph.md A11 (kernels::scale_motion): the rotation angle about the same axis and the
    translation times ratio, in double, rounded to float32; w >= 0. q (1, 4), t (1, 3) float32."""
    w, x, y, z = (float(c) for c in q.reshape(4))
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    sin_half = math.sqrt(x * x + y * y + z * z)
    half = ratio * math.atan2(sin_half, w)
    k = math.sin(half) / sin_half if sin_half > 1e-12 else 0.0
    scaled = [math.cos(half), k * x, k * y, k * z]
    if scaled[0] < 0:
        scaled = [-c for c in scaled]
    q_out = torch.tensor([scaled], dtype=torch.float32, device=q.device)
    t_out = torch.tensor([[ratio * float(c) for c in t.reshape(3)]], dtype=torch.float32, device=t.device)
    return q_out, t_out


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
        self.prev_interval = 0.0               # ... and that pair's interval [s]
        self.ref_timestamp = 0.0               # the reference (last cached) frame's [s]
        self.gap = 1                           # frame intervals from the reference
        self.state = None                      # previous pair's (c, E3)
        self.T_world_prev = np.eye(4)

    @torch.no_grad()
    def push(self, scan: np.ndarray, timestamp: Optional[float] = None,
             trace: Optional[dict] = None) -> StreamResult:
        """timestamp [s]: None for frame_interval a frame (the C++ tools' 0.1 s a frame when a
        sequence has no times.txt)."""
        cfg = self.model.cfg
        if timestamp is None:
            timestamp = self.ref_timestamp + self.options.frame_interval * self.gap \
                if self.prev_points is not None else 0.0
        try:
            points_cam, kept = preprocess(scan, self.Tr, cfg, self.frame_index)
        except ValueError:
            self.gap += 1   # as the C++ guess(): the stream's state is otherwise left as it was
            return StreamResult("empty_frame")
        device = next(self.model.parameters()).device
        points = torch.from_numpy(points_cam).unsqueeze(0).to(device)      # (1, N, 3)
        if trace is not None:
            trace["preprocessed"] = points[0]
        src = self.model.build_pyramid(points, trace)
        if self.prev_points is None:
            # First frame after a reset: it only fills the cache; P_0 = I.
            self._advance(src, points, timestamp)
            return StreamResult("first_frame", points_kept=kept)
        ref = self.prev_pyramid if self.options.reuse_pyramid else self.model.build_pyramid(
            self.prev_points)
        sequential = self.options.sequential_init and self.prev_pose is not None
        init = self.prev_pose if sequential else None
        interval = timestamp - self.ref_timestamp if timestamp > self.ref_timestamp \
            else self.options.frame_interval * self.gap
        how = "sequential" if sequential else "coarse"
        if sequential and self.options.scale_init and self.prev_interval > 0:
            ratio = interval / self.prev_interval
            if ratio > 1.25 or ratio < 0.8:
                init = scale_motion(*self.prev_pose, min(max(ratio, 0.125), 8.0))
                how = "sequential_scaled"
        state = self.state if self.options.temporal else None
        out = self.model.forward_pair(src, ref, init=init, state=state,
                                      relay=self.options.relay, trace=trace)
        T_prev_cur = pose_matrix64(*out.pose)
        T_world_cur = self.T_world_prev @ T_prev_cur
        self.prev_pose = out.pose
        self.prev_interval = interval
        self.state = out.state
        self.T_world_prev = T_world_cur
        self._advance(src, points, timestamp)
        return StreamResult("ok", how, T_prev_cur, T_world_cur, out.poses, kept)

    def _advance(self, src: FramePyramid, points: torch.Tensor, timestamp: float) -> None:
        self.frame_index += 1
        self.ref_timestamp = timestamp
        self.gap = 1
        self.prev_points = points
        # Without reuse only the points are kept; the pyramid is recomputed on the next pair.
        self.prev_pyramid = src if self.options.reuse_pyramid else None
