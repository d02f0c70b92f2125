"""Tests of the simulator (dslo_sim): determinism, plausible scans, geometry, KITTI layout."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))

from dslo_sim import read_calib_tr, read_poses, read_velodyne_bin, write_poses  # noqa: E402
from dslo_sim.__main__ import main as sim_main  # noqa: E402
from dslo_sim.sensor import RayCaster, SensorModel, scan  # noqa: E402
from dslo_sim.simulate import Simulator  # noqa: E402
from dslo_sim.world import TileMesh  # noqa: E402

# ../shared beside the checkout, as CI lays it out
CALIB = Path(__file__).resolve().parents[2].parent / "shared" / "kitti" / "sequences" / "07" / "calib.txt"
REPO_CALIB_FALLBACK = (
    "Tr: 4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 "
    "-7.210626507497e-03 8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 "
    "9.999738645903e-01 4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01\n"
)


@pytest.fixture()
def calib_path(tmp_path) -> Path:
    if CALIB.exists():
        return CALIB
    p = tmp_path / "calib.txt"   # the KITTI 00-02 Tr, if the shared data is absent
    p.write_text(REPO_CALIB_FALLBACK)
    return p


def straight_poses(n: int, step_m: float = 1.0, yaw_rate: float = 0.01) -> np.ndarray:
    """Camera-0 poses driving forward (+z) with a gentle left turn, KITTI convention."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    yaw, pos = 0.0, np.zeros(3)
    for i in range(n):
        c, s = np.cos(yaw), np.sin(yaw)
        poses[i, :3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]   # rotation about the camera y axis
        poses[i, :3, 3] = pos
        pos = pos + step_m * np.array([s, 0.0, c])
        yaw += yaw_rate
    return poses


def test_deterministic_for_a_seed(calib_path):
    poses = straight_poses(12)
    Tr = read_calib_tr(calib_path)
    a = Simulator(poses, Tr, seed=3).scan(5)
    b = Simulator(poses, Tr, seed=3).scan(5)
    c = Simulator(poses, Tr, seed=4).scan(5)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_frame_does_not_depend_on_what_was_simulated_before(calib_path):
    poses = straight_poses(40)
    Tr = read_calib_tr(calib_path)
    sim = Simulator(poses, Tr, seed=1)
    for i in range(0, 36, 5):   # walk far enough to reload the tiles
        sim.scan(i)
    np.testing.assert_array_equal(sim.scan(35), Simulator(poses, Tr, seed=1).scan(35))


def test_scan_is_plausible(calib_path):
    poses = straight_poses(12)
    pts = Simulator(poses, read_calib_tr(calib_path), seed=0).scan(6)
    assert pts.dtype == np.float32 and pts.shape[1] == 4
    assert 80_000 <= len(pts) <= 128_000          # 64 x 2000 firings, minus misses and dropout
    r = np.linalg.norm(pts[:, :3], axis=1)
    assert r.min() >= 2.4 and r.max() <= 120.5
    el = np.degrees(np.arcsin(pts[:, 2] / r))
    assert el.max() < 2.3 and el.min() > -25.2    # HDL-64E vertical field of view
    assert 0.0 <= pts[:, 3].min() and pts[:, 3].max() <= 1.0
    # A road under the sensor: the lowest beams see ground ~1.7 m below the Velodyne.
    near = (r < 8) & (np.abs(pts[:, 1]) < 2)
    assert abs(np.median(pts[near, 2]) + 1.7) < 0.25


def test_known_wall_comes_back_at_its_range():
    # A wall: the plane x = 10 m in the sensor (= world) frame, 100 m x 100 m.
    quad = np.array([[10, -50, -50], [10, 50, -50], [10, -50, 50], [10, 50, 50]], np.float32)
    mesh = TileMesh(quad, np.array([[0, 1, 2], [1, 3, 2]], np.int32), np.array([1, 1], np.int8))
    sensor = SensorModel(dropout=0.0)
    pts = scan(RayCaster(mesh), sensor, np.eye(4), np.random.default_rng(0))
    front = pts[pts[:, 0] > 0]
    assert len(front) > 40_000                     # the whole front half of the scan hits it
    # Range of a hit vs. the true range along its ray, 10 m / cos(angle to the wall normal).
    r = np.linalg.norm(front[:, :3], axis=1)
    r_true = 10.0 * r / front[:, 0]
    err = r - r_true
    assert abs(np.mean(front[:, 0]) - 10.0) < 0.005
    assert abs(np.mean(err)) < 0.005
    assert 0.015 < np.std(err) < 0.03              # ~2 cm range noise
    assert len(pts[pts[:, 0] < 0]) == 0            # nothing behind the sensor


def test_writes_kitti_layout(tmp_path, calib_path):
    poses_path = tmp_path / "poses_in.txt"
    poses = straight_poses(20)
    poses[:, :3, 3] += [5.0, 0.0, 3.0]             # not starting at the origin
    write_poses(poses_path, poses)
    out = tmp_path / "seq"
    assert sim_main([str(poses_path), str(calib_path), str(out), "--frames", "10:14", "--seed", "2"]) == 0
    bins = sorted((out / "velodyne").iterdir())
    assert [b.name for b in bins] == [f"{i:06d}.bin" for i in range(4)]
    for b in bins:
        assert b.stat().st_size % 16 == 0 and b.stat().st_size > 16 * 80_000
    assert (out / "calib.txt").read_bytes() == calib_path.read_bytes()
    assert len((out / "times.txt").read_text().split()) == 4
    gt = read_poses(out / "poses.txt")
    assert gt.shape == (4, 4, 4)
    np.testing.assert_allclose(gt[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(gt[3], np.linalg.inv(poses[10]) @ poses[13], atol=1e-6)
    # The written scan is the one the simulator makes for original frame 12.
    sim = Simulator(read_poses(poses_path), read_calib_tr(calib_path), seed=2)
    np.testing.assert_array_equal(read_velodyne_bin(bins[2]), sim.scan(12))
