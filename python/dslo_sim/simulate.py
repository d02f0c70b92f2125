"""Driving the sensor along a KITTI trajectory through the tiled world."""
from __future__ import annotations

import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .kitti_io import read_calib_tr, read_poses, write_poses, write_velodyne_bin
from .sensor import LaserUnit, RayCaster, SensorModel, scan
from .traffic import Traffic
from .world import (GROUND_DEFECT_TOLERANCE, TiledWorld, Trajectory, WorldParams, consistent_heights,
                    merge_tiles)

REALISM = ("none", "kitti", "random")


def realism_models(realism: str, seed: int, variant: int = 0):
    """(SensorModel, WorldParams) of a realism profile:
      none    instantaneous scans, lasers alike, smooth ground, no traffic (earlier versions);
      kitti   SensorModel.kitti() and WorldParams.kitti(): motion distortion, lasers that differ,
              porous foliage, rough ground, hedges, moving cars;
      random  kitti with a sensor height (1.45-1.95 m above the road), range noise and dropout
              drawn from (seed, variant) (training variety: the cache builder passes the sequence
              number as variant), and motion distortion on for ~70 % of 100-frame segments
              (Simulator.segment_sensor), off for the rest."""
    if realism == "none":
        return SensorModel(), WorldParams()
    if realism == "kitti":
        return SensorModel.kitti(), WorldParams.kitti()
    if realism == "random":
        rng = np.random.default_rng([int(seed), 7070, int(variant)])
        return SensorModel.kitti().randomized(rng), WorldParams.kitti(camera_height=float(rng.uniform(1.45, 1.95)))
    raise ValueError(f"realism must be one of {', '.join(REALISM)}, got {realism!r}")


class Simulator:
    """Scans of one sequence. The world depends on (seed, whole trajectory) only, and each frame's
    sensor noise on (seed, frame index), so any frame range reproduces the same scans."""

    SEGMENT = 100   # frames a segment of the "random" profile

    def __init__(self, poses_cam: np.ndarray, Tr_cam_velo: np.ndarray, seed: int = 0,
                 sensor: SensorModel = SensorModel(), params: WorldParams = WorldParams(),
                 times: np.ndarray | None = None, vary_distortion: bool = False):
        # The path's heights made consistent where it drives a street twice (world.consistent_heights:
        # KITTI's ground-truth altitude drifts); these are the poses simulated and written.
        self.poses_cam = consistent_heights(poses_cam)
        poses_cam = self.poses_cam
        self.Tr = Tr_cam_velo
        self.seed = int(seed)
        self.sensor = sensor
        self.vary_distortion = vary_distortion
        self.times = np.asarray(times, np.float64) if times is not None else 0.1 * np.arange(len(poses_cam))
        if len(self.times) < len(poses_cam):
            raise ValueError(f"{len(self.times)} timestamps for {len(poses_cam)} poses")
        self.world = TiledWorld(poses_cam[:, :3, 3], seed=seed, params=params)
        self.lasers = LaserUnit.draw(sensor, np.random.default_rng([self.seed, 5353]))
        self.traffic = Traffic(self.world.traj, seed, params.traffic_per_km) if params.traffic_per_km else None
        # Tiles are loaded within reach of the sensor plus a margin, and reloaded once the
        # sensor has moved by the margin, so the Embree scene is rebuilt only every ~20 m.
        self._margin = 20.0
        self._center = None
        self._caster = None

    def T_world_velo(self, i: int) -> np.ndarray:
        """Velodyne pose in the world (camera 0 at frame 0): P_cam * Tr."""
        return self.poses_cam[i] @ self.Tr

    def _ensure_scene(self, x: float, z: float) -> None:
        if self._center is not None and np.hypot(x - self._center[0], z - self._center[1]) < self._margin:
            return
        keys = self.world.tiles_near(x, z, self.sensor.max_range + self._margin)
        self.world.drop_tiles_except(set(keys))
        self._caster = RayCaster(merge_tiles([self.world.tile(*k) for k in keys]))
        self._center = (x, z)

    def motion(self, i: int):
        """The sensor's motion over one scan period around frame i, in its own frame: (rotation
        vector, translation), from the neighbouring frames (their mean where both exist)."""
        twists = []
        for a, b in ((i - 1, i), (i, i + 1)):
            if 0 <= a and b < len(self.poses_cam) and self.times[b] > self.times[a]:
                rel = np.linalg.inv(self.T_world_velo(a)) @ self.T_world_velo(b)
                k = self.sensor.scan_period / (self.times[b] - self.times[a])
                twists.append(np.concatenate([Rotation.from_matrix(rel[:3, :3]).as_rotvec(), rel[:3, 3]]) * k)
        xi = np.mean(twists, axis=0) if twists else np.zeros(6)
        return xi[:3], xi[3:]

    def segment_sensor(self, i: int) -> SensorModel:
        """The frame's sensor: with vary_distortion, motion distortion is on for a seeded ~70 % of
        the SEGMENT-frame segments (both kinds of scan in one sequence)."""
        if not self.vary_distortion:
            return self.sensor
        on = np.random.default_rng([self.seed, 8181, i // self.SEGMENT]).uniform() < 0.7
        return replace(self.sensor, motion_distortion=bool(on))

    @staticmethod
    def _columns_towards(T_world_velo, centres, radii, sensor: SensorModel, motion) -> np.ndarray:
        """(columns,) bool: the columns whose azimuth passes within a car's bounding sphere (seen
        from the frame's pose, widened by the sensor's travel during the sweep), so that only
        their rays are cast against the moving cars."""
        c = (centres - T_world_velo[:3, 3]) @ T_world_velo[:3, :3]           # Velodyne frame
        dist = np.maximum(np.hypot(c[:, 0], c[:, 1]), 1e-6)
        travel = 0.5 * np.linalg.norm(motion[1]) if motion is not None else 0.0
        half = np.arcsin(np.minimum(1.0, (radii + travel + 0.5) / dist)) + 0.01
        half = np.where(dist <= radii + travel + 0.5, np.pi, half)            # the sensor is inside
        az = sensor.column_azimuths()[:, None]
        off = np.abs(np.remainder(az - np.arctan2(c[:, 1], c[:, 0])[None] + np.pi, 2 * np.pi) - np.pi)
        return (off <= half[None]).any(axis=1)

    def scan(self, i: int) -> np.ndarray:
        T = self.T_world_velo(i)
        self._ensure_scene(T[0, 3], T[2, 3])
        rng = np.random.default_rng([self.seed, 4242, i])
        sensor = self.segment_sensor(i)
        motion = self.motion(i) if sensor.motion_distortion else None
        dynamic = None
        if self.traffic is not None:
            cars = self.traffic.mesh_at(float(self.times[i]), T[0, 3], T[2, 3], sensor.max_range)
            if cars is not None:
                dynamic = (RayCaster(cars[0]), self._columns_towards(T, cars[1], cars[2], sensor, motion))
        return scan(self._caster, sensor, T, rng, motion=motion,
                    lasers=None if self.lasers.alike else self.lasers, dynamic=dynamic)


def parse_frames(spec: str | None, n: int) -> range:
    if not spec:
        return range(n)
    a, _, b = spec.partition(":")
    start = int(a) if a else 0
    stop = min(int(b) if b else n, n)
    if not 0 <= start < stop:
        raise ValueError(f"bad frame range {spec!r} for {n} poses")
    return range(start, stop)


def default_times_path(calib_path) -> Path:
    return Path(calib_path).with_name("times.txt")


def make_simulator(poses_path, calib_path, seed: int = 0, realism: str = "none", times_path=None,
                   variant: int = 0) -> Simulator:
    """The Simulator of a sequence's files and a realism profile (realism_models); timestamps from
    times_path (default: times.txt beside calib.txt; 0.1 s apart when there is none)."""
    poses = read_poses(poses_path)
    sensor, params = realism_models(realism, seed, variant)
    times_path = Path(times_path) if times_path else default_times_path(calib_path)
    times = np.loadtxt(times_path, ndmin=1) if times_path.exists() else None
    if times is not None and len(times) < len(poses):
        times = None
    return Simulator(poses, read_calib_tr(calib_path), seed=seed, sensor=sensor, params=params, times=times,
                     vary_distortion=realism == "random")


# Written into realism.txt: scans of an earlier world version (before consistent_heights, or of
# its heights-v2) differ on KITTI 00, 02, 05, 08 and 09, so scripts re-simulate a folder without it.
WORLD_VERSION = "heights-v3"


def warn_ground_defects(poses: np.ndarray, frames, realism: str = "none", seed: int = 0,
                        variant: int = 0) -> np.ndarray:
    """The frames (of ``frames``) whose sensor the ground model puts far off its road
    (Trajectory.ground_defects), with a warning on stderr when there are any; returns them.
    ``poses``: the poses simulated (consistent_heights()'s)."""
    _, params = realism_models(realism, seed, variant)
    traj = Trajectory(poses[:, :3, 3], params.camera_height)
    chosen = np.asarray(list(frames), np.int64)
    bad = chosen[np.isin(chosen, traj.ground_defects(poses[:, :3, 3], params.camera_height))]
    if len(bad):
        starts = np.flatnonzero(np.diff(bad, prepend=bad[0] - 2) != 1)
        runs = [f"{bad[a]}-{bad[b - 1]}" if b - a > 1 else f"{bad[a]}"
                for a, b in zip(starts, list(starts[1:]) + [len(bad)])]
        print(f"dslo_sim: warning: at {len(bad)} frames the ground under the sensor is more than {GROUND_DEFECT_TOLERANCE} m "
              f"off its road (the trajectory passes another part of itself at another height; the "
              f"ground is one height field), so their scans are not realistic: frames "
              f"{', '.join(runs[:8])}{' ...' if len(runs) > 8 else ''}", file=sys.stderr)
    return bad


def simulate_sequence(poses_path, calib_path, outdir, frames: range | None = None, seed: int = 0,
                      times_path=None, log=None, realism: str = "none", variant: int = 0) -> None:
    """Write a KITTI-layout sequence: velodyne/NNNNNN.bin, calib.txt, times.txt, poses.txt.

    Frames are renumbered from 0 and poses re-based on the first simulated frame, as KITTI's
    ground truth is relative to its first frame; ``source_frames.txt`` records the original indices.
    """
    outdir = Path(outdir)
    (outdir / "velodyne").mkdir(parents=True, exist_ok=True)
    poses = read_poses(poses_path)
    frames = frames if frames is not None else range(len(poses))
    shutil.copyfile(calib_path, outdir / "calib.txt")
    times_path = Path(times_path) if times_path else default_times_path(calib_path)
    if times_path.exists():
        times = np.loadtxt(times_path, ndmin=1)[list(frames)]
    else:  # KITTI's Velodyne spins at 10 Hz
        times = 0.1 * np.arange(len(frames))
    np.savetxt(outdir / "times.txt", times - times[0] if len(times) else times, fmt="%.6e")
    sim = make_simulator(poses_path, calib_path, seed, realism, times_path, variant)
    poses = sim.poses_cam   # what the simulator drives (consistent_heights'), and the ground truth
    first_inv = np.linalg.inv(poses[frames[0]])
    write_poses(outdir / "poses.txt", first_inv @ poses[list(frames)])
    np.savetxt(outdir / "source_frames.txt", np.asarray(list(frames)), fmt="%d")
    (outdir / "realism.txt").write_text(f"{realism} seed {seed} variant {variant} {WORLD_VERSION}\n")
    warn_ground_defects(poses, frames, realism, seed, variant)
    for k, i in enumerate(frames):
        pts = sim.scan(i)
        write_velodyne_bin(outdir / "velodyne" / f"{k:06d}.bin", pts)
        if log and (k % 100 == 0 or k == len(frames) - 1):
            log(f"frame {i} -> {k:06d}.bin: {len(pts)} points")
