"""A deterministic synthetic scene for the golden vectors: a ground plane and axis-aligned boxes
(buildings, cars, a wall) seen by a 64-beam spinning LiDAR that moves by a known pose between
frames. Points are in the sensor (Velodyne) frame: x forward, y left, z up [m]; KITTI's
calibration of sequence 00 maps them into the camera-0 frame.

Everything is numpy float64 ray casting, then rounded to float32; the range noise comes from
numpy's PCG64 generator, which is the same on every platform.
"""
from __future__ import annotations

import numpy as np

# KITTI odometry sequence 00, calib.txt "Tr" (Velodyne -> camera 0), 3x4.
KITTI_TR_00 = np.array([
    [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
    [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
    [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
])

SENSOR_HEIGHT = 1.73   # [m] above the ground plane
# Boxes (xmin, ymin, zmin, xmax, ymax, zmax) in the world frame (= sensor frame of frame 0).
BOXES = np.array([
    [8.0, 6.0, -1.73, 28.0, 14.0, 6.0],       # building left
    [5.0, -16.0, -1.73, 20.0, -7.0, 9.0],     # building right
    [30.0, -9.0, -1.73, 34.0, 12.0, 4.0],     # wall ahead
    [12.0, 2.5, -1.73, 16.5, 4.3, -0.2],      # parked car left
    [20.0, -4.5, -1.73, 24.0, -2.7, -0.3],    # parked car right
    [-14.0, -12.0, -1.73, -6.0, -5.0, 5.0],   # building behind right
    [-20.0, 5.0, -1.73, -9.0, 10.0, 7.0],     # building behind left
    [3.0, 4.8, -1.73, 3.4, 5.2, 2.5],         # pole
    [-4.0, -3.6, -1.73, -2.0, -2.2, -0.1],    # box behind
])
# HDL-64E-like beams: elevation from +2 deg down to -24.9 deg.
ELEVATIONS_DEG = np.linspace(2.0, -24.9, 64)
AZIMUTH_STEPS = 1024
MAX_RANGE = 40.0      # [m] (the crop keeps |x|, |z| < 30, so corners up to 42 m still test it)
GROUND_KEEP_EVERY = 6  # keep every 6th ground return: the file stays small, the filter is tested


def frame_pose(t: int):
    """Sensor pose of frame t in the world: (R (3, 3), c (3,)), moving forward 0.9 m a frame on a
    gentle left curve (0.8 deg of yaw a frame) with a small pitch oscillation."""
    yaw = np.deg2rad(0.8 * t)
    pitch = np.deg2rad(0.3 * np.sin(t))
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    c = np.array([0.9 * t, 0.02 * t * t, 0.01 * t])
    return Rz @ Ry, c


def _ray_box(origin, dirs, box):
    """Slab test: distance along each unit ray to the box, inf where missed."""
    lo, hi = box[:3], box[3:]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t1 = (lo - origin) * inv
        t2 = (hi - origin) * inv
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= np.maximum(tmin, 0)) & (tmin > 0.5)
    return np.where(hit, tmin, np.inf)


def scan(t: int, seed: int = 0) -> np.ndarray:
    """Frame t as a KITTI-like (n, 4) float32 array: x, y, z in the sensor frame [m], intensity.
    Includes three NaN returns (dropped by the preprocessing)."""
    R, c = frame_pose(t)
    origin = c + R @ np.array([0.0, 0.0, 0.0])
    el = np.deg2rad(ELEVATIONS_DEG)[:, None]
    az = np.linspace(-np.pi, np.pi, AZIMUTH_STEPS, endpoint=False)[None, :]
    d_sensor = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                         np.sin(el) * np.ones_like(az)], axis=-1).reshape(-1, 3)
    dirs = d_sensor @ R.T
    dist = np.full(len(dirs), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = (-SENSOR_HEIGHT - origin[2]) / dirs[:, 2]
    dist = np.where((dirs[:, 2] < 0) & (t_ground > 0), t_ground, dist)
    ground = np.isfinite(dist)
    for box in BOXES:
        dist = np.minimum(dist, _ray_box(origin, dirs, box))
    ground &= dist == t_ground
    thin = ~ground | (np.arange(len(dist)) % GROUND_KEEP_EVERY == 0)
    keep = (dist < MAX_RANGE) & thin
    rng = np.random.default_rng(seed * 1000 + t)
    r = dist[keep] + rng.normal(0.0, 0.01, keep.sum())
    pts = d_sensor[keep] * r[:, None]
    intensity = rng.uniform(0.0, 1.0, keep.sum())
    out = np.concatenate([pts, intensity[:, None]], axis=1).astype(np.float32)
    out[[5, len(out) // 2, len(out) - 3], [0, 1, 2]] = np.nan
    return out


def relative_pose_lidar(t: int) -> np.ndarray:
    """Ground truth 4x4 of frame t in frame t-1, sensor frame."""
    def T(k):
        R, c = frame_pose(k)
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, c
        return M
    return np.linalg.inv(T(t - 1)) @ T(t)


def relative_pose_camera(t: int, Tr: np.ndarray = KITTI_TR_00) -> np.ndarray:
    """The same motion in the camera-0 frame: Tr * T_lidar * Tr^-1."""
    M = np.eye(4)
    M[:3, :] = Tr
    return M @ relative_pose_lidar(t) @ np.linalg.inv(M)
