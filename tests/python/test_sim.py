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


# ---- realism (SensorModel.kitti, WorldParams.kitti, traffic) ---------------------------------------
def _wall_mesh(x: float = 10.0) -> TileMesh:
    quad = np.array([[x, -50, -50], [x, 50, -50], [x, -50, 50], [x, 50, 50]], np.float32)
    return TileMesh(quad, np.array([[0, 1, 2], [1, 3, 2]], np.int32), np.array([1, 1], np.int8))


def test_motion_distortion_follows_the_deskew_convention():
    """Moving +1 m along x during a sweep, clockwise: a column at azimuth a fires at s = -a / 2 pi
    of the period (src/refine/deskew.cpp), from x = s, so the wall at x = 10 comes back at
    10 - s = 10 + a / 2 pi in the sensor frame of that moment; at a = 0 exactly at 10."""
    sensor = SensorModel(dropout=0.0, range_noise_sigma=0.0, azimuth_jitter=0.0, motion_distortion=True)
    pts = scan(RayCaster(_wall_mesh()), sensor, np.eye(4), np.random.default_rng(0),
               motion=(np.zeros(3), np.array([1.0, 0.0, 0.0])))
    front = pts[pts[:, 0] > 0]
    az = np.arctan2(front[:, 1], front[:, 0])
    np.testing.assert_allclose(front[:, 0], 10.0 + az / (2 * np.pi), atol=2e-4)
    # Off, or without a motion, the scan is instantaneous.
    flat = scan(RayCaster(_wall_mesh()), SensorModel(dropout=0.0, range_noise_sigma=0.0, azimuth_jitter=0.0),
                np.eye(4), np.random.default_rng(0), motion=(np.zeros(3), np.array([1.0, 0.0, 0.0])))
    np.testing.assert_allclose(flat[flat[:, 0] > 0, 0], 10.0, atol=2e-4)


def test_rotation_during_the_sweep_turns_the_columns():
    """Yawing +0.1 rad a sweep (left), the column fired at s sees the world turned by 0.1 s: a
    wall point's azimuth in the sensor frame of its moment is its world azimuth minus 0.1 s."""
    sensor = SensorModel(dropout=0.0, range_noise_sigma=0.0, azimuth_jitter=0.0, motion_distortion=True)
    pts = scan(RayCaster(_wall_mesh()), sensor, np.eye(4), np.random.default_rng(0),
               motion=(np.array([0.0, 0.0, 0.1]), np.zeros(3)))
    front = pts[pts[:, 0] > 0]
    az = np.arctan2(front[:, 1], front[:, 0])            # the column's azimuth
    s = -az / (2 * np.pi)
    world_az = az + 0.1 * s
    # The hit on the wall x = 10 along world azimuth world_az, seen from the turned sensor.
    np.testing.assert_allclose(np.hypot(front[:, 0], front[:, 1]) * np.cos(world_az), 10.0, atol=2e-3)


def test_lasers_differ_by_unit():
    from dslo_sim.sensor import LaserUnit
    sensor = SensorModel(dropout=0.0, azimuth_jitter=0.0, beam_noise_spread=0.5, range_noise_sigma=0.03)
    lasers = LaserUnit.draw(sensor, np.random.default_rng(7))
    assert not lasers.alike and lasers.noise_factor.std() > 0.2
    pts = scan(RayCaster(_wall_mesh()), sensor, np.eye(4), np.random.default_rng(0), lasers=lasers)
    front = pts[pts[:, 0] > 0]
    el = np.arcsin(front[:, 2] / np.linalg.norm(front[:, :3], axis=1))
    laser = np.argmin(np.abs(el[:, None] - sensor.elevations_rad()[None]), axis=1)
    err = np.linalg.norm(front[:, :3], axis=1) - 10.0 * np.linalg.norm(front[:, :3], axis=1) / front[:, 0]
    lo, hi = np.argmin(lasers.noise_factor), np.argmax(lasers.noise_factor)
    assert err[laser == hi].std() > 1.5 * err[laser == lo].std()
    assert LaserUnit.draw(SensorModel(), np.random.default_rng(7)).alike


def test_realistic_profiles_are_deterministic_and_vary(calib_path, tmp_path):
    from dslo_sim.simulate import make_simulator
    poses_path = tmp_path / "poses.txt"
    write_poses(poses_path, straight_poses(260, step_m=1.2))
    a = make_simulator(poses_path, calib_path, seed=2, realism="random", variant=3)
    b = make_simulator(poses_path, calib_path, seed=2, realism="random", variant=3)
    c = make_simulator(poses_path, calib_path, seed=2, realism="random", variant=4)
    np.testing.assert_array_equal(a.scan(150), b.scan(150))
    assert a.sensor != c.sensor or a.world.params != c.world.params
    # Distortion per 100-frame segment: both kinds over a long drive, ~70 % distorted, and the
    # same for every frame of a segment.
    long_path = tmp_path / "long.txt"
    write_poses(long_path, straight_poses(4000, step_m=1.0))
    d = make_simulator(long_path, calib_path, seed=2, realism="random", variant=3)
    kinds = [d.segment_sensor(i).motion_distortion for i in range(0, 4000, 100)]
    assert 0.45 <= np.mean(kinds) <= 0.9
    assert all(d.segment_sensor(i).motion_distortion == kinds[1] for i in range(100, 200, 7))
    assert not make_simulator(long_path, calib_path, seed=2, realism="kitti").vary_distortion
    with pytest.raises(ValueError, match="realism"):
        make_simulator(poses_path, calib_path, realism="photoreal")


def test_traffic_is_cast_where_it_can_be_seen(calib_path, tmp_path):
    """Only the columns towards a moving car are cast against the cars; casting every ray gives
    the same scan; and every car moves."""
    from dslo_sim.simulate import make_simulator
    poses_path = tmp_path / "poses.txt"
    write_poses(poses_path, straight_poses(400, step_m=1.0, yaw_rate=0.0))
    sim = make_simulator(poses_path, calib_path, seed=1, realism="kitti")
    seen = 0
    for i in range(40, 400, 40):
        T = sim.T_world_velo(i)
        cars = sim.traffic.mesh_at(float(sim.times[i]), T[0, 3], T[2, 3], 120.0)
        if cars is None:
            continue
        seen += 1
        sim._ensure_scene(T[0, 3], T[2, 3])
        motion = sim.motion(i)
        cols = Simulator._columns_towards(T, cars[1], cars[2], sim.sensor, motion)
        assert 0 < cols.sum() < len(cols)
        lasers = None if sim.lasers.alike else sim.lasers
        part = scan(sim._caster, sim.sensor, T, np.random.default_rng(5), motion, lasers, (RayCaster(cars[0]), cols))
        full = scan(sim._caster, sim.sensor, T, np.random.default_rng(5), motion, lasers,
                    (RayCaster(cars[0]), np.ones_like(cols)))
        np.testing.assert_array_equal(part, full)
    assert seen >= 3
    t0, t1 = sim.traffic.s0 + sim.traffic.speed * 0.0, sim.traffic.s0 + sim.traffic.speed * 1.0
    assert np.all(np.abs(t1 - t0) >= 4.0)           # every car moves 4-15 m a second


def test_a_street_driven_twice_at_two_heights_gets_one_ground():
    """Where the trajectory drives the same street again 4 m higher (0.3 m to the side; KITTI 08's
    ground truth does so, its altitude drifted), the one height field puts the ground metres off
    the sensor: those frames are flagged. consistent_heights() brings both passes to one height,
    keeping the steps of each pass, and leaves none; a path at one height comes back as it was."""
    from dslo_sim.simulate import warn_ground_defects
    from dslo_sim.world import Trajectory, consistent_heights

    out = straight_poses(120, step_m=1.0, yaw_rate=0.0)           # 120 m along +z
    back = straight_poses(120, step_m=1.0, yaw_rate=0.0)
    back[:, :3, :3] = np.diag([-1.0, 1.0, -1.0])                   # turned round
    back[:, 0, 3] = 0.3                                            # 0.3 m to the side
    back[:, 2, 3] = 119.0 - np.arange(120)                         # coming back along -z
    flat = np.concatenate([out, back])
    raised = flat.copy()
    raised[120:, 1, 3] -= 4.0                                      # world y is down: 4 m higher
    raised[110:120, 1, 3] -= np.linspace(0.4, 4.0, 10)             # the turn climbs (at 40 %)

    def defects(poses):
        return Trajectory(poses[:, :3, 3], 1.65).ground_defects(poses[:, :3, 3], 1.65)

    assert len(defects(flat)) == 0
    np.testing.assert_array_equal(consistent_heights(flat), flat)
    assert len(defects(raised)) > 200                              # both passes, most frames
    fixed = consistent_heights(raised)
    assert len(defects(fixed)) == 0
    assert np.array_equal(warn_ground_defects(raised, range(240)), defects(raised))
    assert len(warn_ground_defects(fixed, range(240))) == 0
    np.testing.assert_array_equal(fixed[:, :3, :3], raised[:, :3, :3])       # rotations kept
    np.testing.assert_array_equal(fixed[:, [0, 2], 3], raised[:, [0, 2], 3])  # and x, z
    # Where the passes are 50 m of path apart or more (frames 0-93 and their partners), one height;
    # each pass stays level there (its steps were zero).
    assert np.abs(fixed[:90, 1, 3] - fixed[150:, 1, 3][::-1]).max() < 0.05
    assert np.abs(np.diff(fixed[:90, 1, 3])).max() < 0.01


def test_a_slope_driven_twice_keeps_the_grade_the_camera_shows():
    """A 6 % slope driven up, turned round and driven down 3 m higher (the altitude drifted), then
    on down the slope past the start, 40 frames level in the ground truth though the camera
    still pitches down: consistent_heights() puts both passes on one ground and gives every step
    the grade the camera's pitch shows (heights-v2 kept any step under 15 % where no other pass
    held it, and left those frames level against the pitch)."""
    from dslo_sim.world import Trajectory, consistent_heights

    def pitched(theta):   # rotation about the camera x axis: the optical axis rises by theta
        c, s = np.cos(theta), np.sin(theta)
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])

    grade, n, past = 0.06, 120, 40
    up = np.tile(np.eye(4), (n, 1, 1))
    up[:, :3, :3] = pitched(np.arctan(grade))
    up[:, 2, 3] = np.arange(n)                                      # 1 m a frame along +z
    up[:, 1, 3] = -grade * np.arange(n)                             # world y is down
    down = np.tile(np.eye(4), (n + past, 1, 1))
    down[:, :3, :3] = np.diag([-1.0, 1.0, -1.0]) @ pitched(-np.arctan(grade))
    down[:, 0, 3] = 0.3                                             # 0.3 m to the side
    down[:, 2, 3] = n - 1 - np.arange(n + past)                     # back along -z, past z = 0
    height_down = grade * (n - 1) + 3.0 - grade * np.arange(n + past)   # 3 m too high
    height_down[n:] = height_down[n - 1]                            # then level, against the pitch
    down[:, 1, 3] = -height_down
    poses = np.concatenate([up, down])

    fixed = consistent_heights(poses)
    np.testing.assert_array_equal(fixed[:, :3, :3], poses[:, :3, :3])
    np.testing.assert_array_equal(fixed[:, [0, 2], 3], poses[:, [0, 2], 3])
    assert len(Trajectory(fixed[:, :3, 3], 1.65).ground_defects(fixed[:, :3, 3], 1.65)) == 0
    h_up, h_down = -fixed[:n, 1, 3], -fixed[n:, 1, 3]
    inner = slice(5, n - 5)
    assert np.abs(h_up[inner] - h_down[:n][::-1][inner]).max() < 0.05   # one ground
    np.testing.assert_allclose(np.diff(h_up[inner]), grade, atol=0.005)
    np.testing.assert_allclose(np.diff(h_down[5:]), -grade, atol=0.005)  # past the start too
