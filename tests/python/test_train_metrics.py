"""The Python KITTI metric and the lagged-ground-truth floor, against hand-computed cases."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))

from dslo_train.metrics import kitti_metrics, kitti_segments, lagged_ground_truth  # noqa: E402


def straight(n: int, step: float = 1.0) -> np.ndarray:
    p = np.tile(np.eye(4), (n, 1, 1))
    p[:, 2, 3] = step * np.arange(n)      # forward along camera z, 1 m a frame
    return p


def rot_y(theta: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


def test_perfect_estimate_has_zero_error():
    gt = straight(300)
    m = kitti_metrics(gt.copy(), gt)
    assert m["rte_pct"] == 0.0 and m["rre_deg_per_100m"] == 0.0


def test_scaled_translation():
    # 201 frames = 200 m: only 100 m segments fit, from frames 0, 10, ..., 90, each ending 101
    # frames later (the first frame *beyond* 100 m). A 1 % long estimate errs by 1.01 m / 100 m.
    gt = straight(201)
    est = straight(201, 1.01)
    segs = kitti_segments(est, gt)
    assert [s[0] for s in segs] == list(range(0, 100, 10)) and {s[1] for s in segs} == {100}
    m = kitti_metrics(est, gt)
    assert m["segments"] == 10
    assert m["rte_pct"] == pytest.approx(1.01, abs=1e-9)
    assert m["rre_deg_per_100m"] == pytest.approx(0.0, abs=1e-9)


def test_rotation_jump():
    # 111 frames: one segment, frames 0 -> 101. From frame 50 on, the estimate is the ground
    # truth rotated by theta about the origin: error pose = inv(G_101) R(-theta) G_101, a rotation
    # by theta with a translation of 2 * 101 m * sin(theta / 2).
    theta = 0.01
    gt = straight(111)
    est = gt.copy()
    est[50:] = rot_y(theta) @ gt[50:]
    m = kitti_metrics(est, gt)
    assert m["segments"] == 1
    assert m["rre_deg_per_100m"] == pytest.approx(np.degrees(theta), rel=1e-9)       # 0.573 deg / 100 m
    assert m["rte_pct"] == pytest.approx(2 * 101 * np.sin(theta / 2), rel=1e-9)       # 1.00999 %


def test_short_trajectory_has_no_segment():
    m = kitti_metrics(straight(50), straight(50))
    assert m["segments"] == 0 and np.isnan(m["rte_pct"])


def test_lagged_ground_truth():
    # Accelerating along z: steps 1, 2, 3, ... m; the floor moves each frame by the previous step.
    n = 6
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 2, 3] = np.cumsum(np.arange(n))          # 0, 1, 3, 6, 10, 15
    est = lagged_ground_truth(gt)
    np.testing.assert_allclose(est[:, 2, 3], [0, 0, 1, 3, 6, 10])
    # Constant velocity is predicted exactly, after the first frame's missing motion.
    gt = straight(5) @ rot_y(0.0)
    est = lagged_ground_truth(gt)
    np.testing.assert_allclose(est[1:, :3, 3] + [0, 0, 1], gt[1:, :3, 3], atol=1e-12)


def test_forward_motion_ratio_sees_an_under_estimate():
    from dslo_train.metrics import forward_motion_ratio
    gt = np.tile(np.eye(4), (6, 1, 1))
    gt[:, 2, 3] = [0.0, 1.0, 2.0, 3.0, 3.05, 4.05]       # one frame nearly stands still
    est = gt.copy()
    est[:, 2, 3] = 0.5 * gt[:, 2, 3]
    r = forward_motion_ratio(est, gt)
    assert r["moving_frames"] == 4
    assert abs(r["forward_ratio_sum"] - 0.5) < 1e-12 and abs(r["forward_ratio_mean"] - 0.5) < 1e-12
    assert forward_motion_ratio(gt, gt)["forward_ratio_mean"] == 1.0
    assert np.isnan(forward_motion_ratio(np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (3, 1, 1)))["forward_ratio_sum"])
