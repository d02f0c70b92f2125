"""libdslo in Python: DSLO LiDAR odometry and its selection kernels (bindings/python/README.md).

    import dslo, numpy as np
    model = dslo.Model.load(dslo.default_model_path())
    odo = dslo.Odometry(model, T_cam_lidar=Tr, options=dslo.OdometryOptions(num_threads=1))
    r = odo.push(scan, timestamp=t)        # scan: (N, 4) or (N, 3) float32, sensor frame [m]
    if r.ok: use(r.T_world_cur)            # (4, 4) float64, camera 0 (KITTI convention)

    idx = dslo.fps(xyz, 1024)              # (n, 3) -> (1024,), or (B, n, 3) -> (B, 1024) int64
    nn = dslo.knn(query, points, 16)       # (m, 3), (n, 3) -> (m, 16) int64 (or batched)
    grp = dslo.ball_query(query, points, 0.5, 16)
"""
from __future__ import annotations

import os

from ._dslo import (  # noqa: F401
    Error,
    FrameResult,
    FrameStatus,
    Grouping,
    InitSource,
    LevelConfig,
    Model,
    ModelConfig,
    Odometry,
    OdometryOptions,
    RefineOptions,
    RefinePrior,
    RefineReport,
    RefineStatus,
    RelayMode,
    StageTimings,
    __version__,
    ball_query,
    batchnorm_relu_backward,
    batchnorm_relu_forward,
    batchnorm_relu_max_backward,
    batchnorm_relu_max_forward,
    fps,
    knn,
    linear,
    linear_weight_gradient,
)


def default_model_path() -> str:
    """The default model shipped in the package (models/dslo_default.safetensors of the source
    tree; see MODEL_CARD.md beside it: an undertrained model)."""
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "models",
                        "dslo_default.safetensors")


__all__ = [
    "Error", "FrameResult", "FrameStatus", "Grouping", "InitSource", "LevelConfig", "Model",
    "ModelConfig", "Odometry", "OdometryOptions", "RefineOptions", "RefinePrior", "RefineReport",
    "RefineStatus", "RelayMode", "StageTimings", "__version__", "ball_query", "default_model_path",
    "fps", "knn",
]
