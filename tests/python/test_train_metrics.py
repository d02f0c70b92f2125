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


def _turning(n: int) -> np.ndarray:
    """A trajectory that drives forward 1 m a frame while yawing and rolling a little."""
    from scipy.spatial.transform import Rotation
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec(np.radians([0.05, 0.8, 0.1])).as_matrix()
    step[2, 3] = 1.0
    p = [np.eye(4)]
    for _ in range(n - 1):
        p.append(p[-1] @ step)
    return np.array(p)


def _with_bias(gt: np.ndarray, bias_deg) -> np.ndarray:
    """gt's motions, each followed by the same small rotation (a constant bias a frame)."""
    from scipy.spatial.transform import Rotation
    from dslo_train.metrics import relative_motions
    from dslo_train.symmetry import compose
    b = np.eye(4)
    b[:3, :3] = Rotation.from_rotvec(np.radians(bias_deg)).as_matrix()
    return compose(relative_motions(gt) @ b)


def test_rotation_bias_is_the_constant_error_a_frame():
    from dslo_train.metrics import rotation_bias
    gt = _turning(200)
    m = rotation_bias(_with_bias(gt, [0.01, -0.02, 0.03]), gt)
    np.testing.assert_allclose(m["rotation_bias_deg"], [0.01, -0.02, 0.03], atol=1e-9)
    np.testing.assert_allclose(m["rotation_spread_deg"], 0.0, atol=1e-9)
    assert rotation_bias(gt, gt)["rotation_bias_deg"] == pytest.approx([0, 0, 0], abs=1e-12)


def test_mirror_average_cancels_a_left_right_bias_and_keeps_pitch():
    """A network with its own constant bias b (in its frame) errs by b on the sequence and by b
    on the mirrored one; reflected back, the second is M b M: yaw and roll change sign, pitch
    does not, so the average keeps only the pitch."""
    from dslo_train.metrics import rotation_bias
    from dslo_train.symmetry import MIRROR, compare, mirror_average
    gt = _turning(300)
    gt_mirrored = np.einsum("ij,njk,kl->nil", MIRROR, gt, MIRROR)
    bias = [0.01, -0.02, 0.03]
    est, est_mirrored = _with_bias(gt, bias), _with_bias(gt_mirrored, bias)
    m = rotation_bias(mirror_average(est, est_mirrored), gt)
    np.testing.assert_allclose(m["rotation_bias_deg"], [0.01, 0.0, 0.0], atol=2e-6)
    rows = compare(gt, est, est_mirrored)
    assert [r["name"] for r in rows] == ["estimate", "mirrored, reflected back", "average"]
    np.testing.assert_allclose(rows[1]["rotation_bias_deg"], [0.01, 0.02, -0.03], atol=1e-9)
    assert rows[2]["rre_deg_per_100m"] < rows[0]["rre_deg_per_100m"]


def test_mirror_sequence_reflects_scans_and_poses_and_is_its_own_inverse(tmp_path):
    from dslo_sim.kitti_io import read_poses, read_velodyne_bin, write_poses, write_velodyne_bin
    from dslo_train.symmetry import MIRROR, mirror_sequence
    src = tmp_path / "src"
    (src / "velodyne").mkdir(parents=True)
    Tr = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1.0]])
    (src / "calib.txt").write_text("Tr: " + " ".join(f"{v:.9e}" for v in Tr[:3].ravel()) + "\n")
    (src / "times.txt").write_text("0.0\n0.1\n")
    poses = _turning(2)
    write_poses(src / "poses.txt", poses)
    rng = np.random.default_rng(0)
    scans = [rng.uniform(-20, 20, (50, 4)).astype(np.float32) for _ in range(2)]
    for i, s in enumerate(scans):
        write_velodyne_bin(src / "velodyne" / f"{i:06d}.bin", s)
    assert mirror_sequence(src, tmp_path / "m") == 2
    assert (tmp_path / "m" / "times.txt").read_text() == "0.0\n0.1\n"
    np.testing.assert_allclose(read_poses(tmp_path / "m" / "poses.txt"),
                               np.einsum("ij,njk,kl->nil", MIRROR, poses, MIRROR), atol=1e-8)
    mirrored = read_velodyne_bin(tmp_path / "m" / "velodyne" / "000000.bin")
    cam = scans[0][:, :3] @ Tr[:3, :3].T + Tr[:3, 3]
    cam_m = mirrored[:, :3] @ Tr[:3, :3].T + Tr[:3, 3]
    np.testing.assert_allclose(cam_m, cam * [-1, 1, 1], atol=1e-4)
    np.testing.assert_array_equal(mirrored[:, 3], scans[0][:, 3])   # intensity kept
    mirror_sequence(tmp_path / "m", tmp_path / "mm")
    np.testing.assert_allclose(read_velodyne_bin(tmp_path / "mm" / "velodyne" / "000001.bin"), scans[1], atol=1e-4)
    with pytest.raises(FileNotFoundError, match="no .bin scans"):
        mirror_sequence(tmp_path / "empty", tmp_path / "x")
