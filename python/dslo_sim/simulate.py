"""Driving the sensor along a KITTI trajectory through the tiled world."""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Iterator

import numpy as np

from .kitti_io import read_calib_tr, read_poses, write_poses, write_velodyne_bin
from .sensor import RayCaster, SensorModel, scan
from .world import TiledWorld, WorldParams, merge_tiles


class Simulator:
    """Scans of one sequence. The world depends on (seed, whole trajectory) only, and each frame's
    sensor noise on (seed, frame index), so any frame range reproduces the same scans."""

    def __init__(self, poses_cam: np.ndarray, Tr_cam_velo: np.ndarray, seed: int = 0,
                 sensor: SensorModel = SensorModel(), params: WorldParams = WorldParams()):
        self.poses_cam = poses_cam
        self.Tr = Tr_cam_velo
        self.seed = int(seed)
        self.sensor = sensor
        self.world = TiledWorld(poses_cam[:, :3, 3], seed=seed, params=params)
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

    def scan(self, i: int) -> np.ndarray:
        T = self.T_world_velo(i)
        self._ensure_scene(T[0, 3], T[2, 3])
        rng = np.random.default_rng([self.seed, 4242, i])
        return scan(self._caster, self.sensor, T, rng)


def parse_frames(spec: str | None, n: int) -> range:
    if not spec:
        return range(n)
    a, _, b = spec.partition(":")
    start = int(a) if a else 0
    stop = min(int(b) if b else n, n)
    if not 0 <= start < stop:
        raise ValueError(f"bad frame range {spec!r} for {n} poses")
    return range(start, stop)


def iter_scans(poses_path, calib_path, frames: range | None = None, seed: int = 0) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, (n, 4) Velodyne points) for each frame, without writing anything."""
    poses = read_poses(poses_path)
    sim = Simulator(poses, read_calib_tr(calib_path), seed=seed)
    for i in (frames if frames is not None else range(len(poses))):
        yield i, sim.scan(i)


def simulate_sequence(poses_path, calib_path, outdir, frames: range | None = None, seed: int = 0,
                      times_path=None, log=None) -> None:
    """Write a KITTI-layout sequence: velodyne/NNNNNN.bin, calib.txt, times.txt, poses.txt.

    Frames are renumbered from 0 and poses re-based on the first simulated frame, as KITTI's
    ground truth is relative to its first frame; ``source_frames.txt`` records the original indices.
    """
    outdir = Path(outdir)
    (outdir / "velodyne").mkdir(parents=True, exist_ok=True)
    poses = read_poses(poses_path)
    frames = frames if frames is not None else range(len(poses))
    shutil.copyfile(calib_path, outdir / "calib.txt")
    times_path = Path(times_path) if times_path else Path(calib_path).with_name("times.txt")
    if times_path.exists():
        times = np.loadtxt(times_path, ndmin=1)[list(frames)]
    else:  # KITTI's Velodyne spins at 10 Hz
        times = 0.1 * np.arange(len(frames))
    np.savetxt(outdir / "times.txt", times - times[0] if len(times) else times, fmt="%.6e")
    first_inv = np.linalg.inv(poses[frames[0]])
    write_poses(outdir / "poses.txt", first_inv @ poses[list(frames)])
    np.savetxt(outdir / "source_frames.txt", np.asarray(list(frames)), fmt="%d")
    for k, (i, pts) in enumerate(iter_scans(poses_path, calib_path, frames, seed)):
        write_velodyne_bin(outdir / "velodyne" / f"{k:06d}.bin", pts)
        if log and (k % 100 == 0 or k == len(frames) - 1):
            log(f"frame {i} -> {k:06d}.bin: {len(pts)} points")
