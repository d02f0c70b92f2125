"""Reading and writing the KITTI odometry file formats (poses, calib Tr, velodyne bins)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def read_poses(path: str | Path) -> np.ndarray:
    """KITTI poses file -> (n, 4, 4) float64: pose of camera 0 at frame i in camera 0 at frame 0."""
    rows = np.loadtxt(path, dtype=np.float64, ndmin=2)
    if rows.shape[1] != 12:
        raise ValueError(f"{path}: expected 12 values a line, got {rows.shape[1]}")
    poses = np.tile(np.eye(4), (rows.shape[0], 1, 1))
    poses[:, :3, :4] = rows.reshape(-1, 3, 4)
    return poses


def write_poses(path: str | Path, poses: np.ndarray) -> None:
    """(n, 4, 4) poses -> KITTI poses file (3x4 row-major a line)."""
    flat = np.asarray(poses, dtype=np.float64)[:, :3, :4].reshape(-1, 12)
    np.savetxt(path, flat, fmt="%.9e")


def read_calib_tr(path: str | Path) -> np.ndarray:
    """The ``Tr:`` line of a KITTI calib.txt as a 4x4 (maps Velodyne points to camera 0)."""
    for line in Path(path).read_text().splitlines():
        key, _, values = line.partition(":")
        if key.strip() == "Tr":
            tr = np.eye(4)
            tr[:3, :4] = np.array(values.split(), dtype=np.float64).reshape(3, 4)
            return tr
    raise ValueError(f"{path}: no 'Tr:' line")


def read_velodyne_bin(path: str | Path) -> np.ndarray:
    """KITTI velodyne scan -> (n, 4) float32 x, y, z [m, Velodyne frame], intensity."""
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise ValueError(f"{path}: size {data.size * 4} bytes is not a multiple of 16")
    return data.reshape(-1, 4)


def write_velodyne_bin(path: str | Path, points_xyzi: np.ndarray) -> None:
    pts = np.ascontiguousarray(points_xyzi, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"velodyne points must be (n, 4), got {pts.shape}")
    pts.tofile(path)
