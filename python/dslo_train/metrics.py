"""The KITTI odometry devkit metric (Geiger et al., CVPR 2012), re-implemented from its definition:
segments of 100, 200, ..., 800 m of path length starting at every 10th frame; for a segment from
frame f to the first frame l whose path distance exceeds dist[f] + L, the error pose is
``inv(inv(E_f) E_l) inv(G_f) G_l``; its translation norm / L and rotation angle / L are averaged
over all segments. Reported as RTE [%] and RRE [deg / 100 m]. Used when dslo_eval is not built.
"""
from __future__ import annotations

import numpy as np

LENGTHS_M = (100, 200, 300, 400, 500, 600, 700, 800)
STEP_FRAMES = 10


def path_distances(poses: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(d)])


def rotation_angle(R: np.ndarray) -> float:
    """Angle [rad] of a rotation matrix, acos((trace - 1) / 2) clamped to [-1, 1]."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def kitti_segments(est: np.ndarray, gt: np.ndarray, lengths=LENGTHS_M, step=STEP_FRAMES):
    """-> list of (first frame, length [m], t_err [m/m], r_err [rad/m]). est, gt (n, 4, 4)."""
    if est.shape != gt.shape:
        raise ValueError(f"estimate has {len(est)} poses, ground truth {len(gt)}")
    dist = path_distances(gt)
    out = []
    for first in range(0, len(gt), step):
        for length in lengths:
            beyond = np.nonzero(dist > dist[first] + length)[0]
            beyond = beyond[beyond >= first]
            if not len(beyond):
                continue
            last = int(beyond[0])
            d_gt = np.linalg.inv(gt[first]) @ gt[last]
            d_est = np.linalg.inv(est[first]) @ est[last]
            err = np.linalg.inv(d_est) @ d_gt
            out.append((first, length, float(np.linalg.norm(err[:3, 3])) / length,
                        rotation_angle(err[:3, :3]) / length))
    return out


def kitti_metrics(est: np.ndarray, gt: np.ndarray) -> dict:
    """RTE [%] and RRE [deg/100 m], means over every segment (NaN when the trajectory is
    shorter than 100 m), and the segment count."""
    segs = kitti_segments(est, gt)
    if not segs:
        return {"rte_pct": float("nan"), "rre_deg_per_100m": float("nan"), "segments": 0}
    t = np.mean([s[2] for s in segs])
    r = np.mean([s[3] for s in segs])
    return {"rte_pct": 100.0 * t, "rre_deg_per_100m": np.degrees(r) * 100.0, "segments": len(segs)}


def lagged_ground_truth(gt: np.ndarray) -> np.ndarray:
    """The floor: each frame moves exactly as the previous frame truly moved (constant velocity
    fed by a one-frame-late oracle). T_est(t-1, t) = T_gt(t-2, t-1); the first motion is identity."""
    est = np.tile(np.eye(4), (len(gt), 1, 1))
    for t in range(2, len(gt)):
        est[t] = est[t - 1] @ (np.linalg.inv(gt[t - 2]) @ gt[t - 1])
    return est


def forward_motion_ratio(est: np.ndarray, gt: np.ndarray, min_step_m: float = 0.2) -> dict:
    """How much of the true forward motion an estimate recovers, frame to frame, in camera 0's
    frame (z forward): over the frames whose true step moves at least min_step_m forward,
      ratio_sum   sum of estimated forward steps / sum of true ones (what a path length shows),
      ratio_mean  the mean of the per-frame ratios (issue 14's "mean ratio of estimated to true
                  forward motion").
    Below 1: the estimate under-estimates motion. NaN when no frame moves that much."""
    if est.shape != gt.shape:
        raise ValueError(f"estimate has {len(est)} poses, ground truth {len(gt)}")
    step_est = np.array([(np.linalg.inv(est[i - 1]) @ est[i])[2, 3] for i in range(1, len(est))])
    step_gt = np.array([(np.linalg.inv(gt[i - 1]) @ gt[i])[2, 3] for i in range(1, len(gt))])
    moving = step_gt >= min_step_m
    if not moving.any():
        return {"forward_ratio_sum": float("nan"), "forward_ratio_mean": float("nan"), "moving_frames": 0}
    return {"forward_ratio_sum": float(step_est[moving].sum() / step_gt[moving].sum()),
            "forward_ratio_mean": float(np.mean(step_est[moving] / step_gt[moving])),
            "moving_frames": int(moving.sum())}


def _rotation_vectors(R: np.ndarray) -> np.ndarray:
    """Axis-angle [rad] of rotation matrices (n, 3, 3) -> (n, 3) (angles below pi)."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sin2 = 2.0 * np.sin(angle)
    # angle / (2 sin angle) -> 1/2 as angle -> 0 (the rotation's skew part is then the vector).
    scale = np.where(sin2 > 1e-12, angle / np.where(sin2 > 1e-12, sin2, 1.0), 0.5)
    return axis * scale[:, None]


def relative_motions(poses: np.ndarray) -> np.ndarray:
    """Frame-to-frame motions inv(P_t-1) P_t of a trajectory (n, 4, 4) -> (n-1, 4, 4)."""
    return np.einsum("nij,njk->nik", np.linalg.inv(poses[:-1]), poses[1:])


def rotation_bias(est: np.ndarray, gt: np.ndarray) -> dict:
    """The mean frame-to-frame rotation error, as a vector in camera 0's axes (x pitch, y yaw,
    z roll) [deg a frame], and its spread: the error of frame t is the axis-angle of
    inv(G_t-1,t) E_t-1,t. A mean that stays the same sign over a sequence accumulates into drift
    (0.01 deg a frame is ~1.5 deg per 100 m at KITTI's ~0.65-1 m a frame), the spread only as a
    random walk, so this separates what biases a model from what makes it noisy."""
    if est.shape != gt.shape:
        raise ValueError(f"estimate has {len(est)} poses, ground truth {len(gt)}")
    rel_est, rel_gt = relative_motions(est), relative_motions(gt)
    err = np.einsum("nji,njk->nik", rel_gt[:, :3, :3], rel_est[:, :3, :3])  # R_gt^T R_est
    v = np.degrees(_rotation_vectors(err))
    return {"rotation_bias_deg": [float(x) for x in v.mean(axis=0)],
            "rotation_spread_deg": [float(x) for x in v.std(axis=0)]}
