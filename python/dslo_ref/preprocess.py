"""Preprocessing of one scan (docs/network.md "Preprocessing", layer_graph.md decision 1) on numpy
arrays, exactly as the C++ engine does it: Tr into the camera frame in float32, the filters, and
a SplitMix64-driven Fisher-Yates sample of exactly N points."""
from __future__ import annotations

import numpy as np

MASK64 = (1 << 64) - 1
GOLDEN_GAMMA = 0x9E3779B97F4A7C15


class SplitMix64:
    """The standard SplitMix64 on Python ints masked to 64 bits (the readable reference)."""

    def __init__(self, state: int):
        self.state = state & MASK64

    def next(self) -> int:
        self.state = (self.state + GOLDEN_GAMMA) & MASK64
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        return z ^ (z >> 31)


def splitmix64_stream(state: int, count: int) -> np.ndarray:
    """The first `count` outputs of SplitMix64(state) as uint64, vectorised: output i mixes
    state + (i+1) * gamma, so no loop is needed. Equal to SplitMix64(state).next() repeated."""
    with np.errstate(over="ignore"):
        steps = np.arange(1, count + 1, dtype=np.uint64)
        z = np.uint64(state & MASK64) + steps * np.uint64(GOLDEN_GAMMA)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def sample_state(sample_seed: int, frame_index: int) -> int:
    """Initial SplitMix64 state: sample_seed * 2^32 + frame_index (mod 2^64)."""
    return (sample_seed * (1 << 32) + frame_index) & MASK64


def fisher_yates(n: int, state: int) -> np.ndarray:
    """Permutation of range(n): for i = n-1 down to 1, j = next() % (i + 1), swap perm[i], perm[j].
    The i-th draw (i = n-1 first) is the (n-1-i)-th output of the stream."""
    perm = np.arange(n, dtype=np.int64)
    if n < 2:
        return perm
    draws = splitmix64_stream(state, n - 1)
    bounds = np.arange(n, 1, -1, dtype=np.uint64)           # i + 1 for i = n-1 .. 1
    js = (draws % bounds).astype(np.int64).tolist()
    p = perm.tolist()
    for i, j in zip(range(n - 1, 0, -1), js):
        p[i], p[j] = p[j], p[i]
    return np.asarray(p, dtype=np.int64)


def transform_to_camera(points_lidar: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """y_r = ((Tr_r0*x + Tr_r1*y) + Tr_r2*z) + Tr_r3 in float32 (Tr rounded to float32 first).
    Each numpy ufunc rounds once, so there is no fused multiply-add."""
    T = np.asarray(Tr, dtype=np.float32).reshape(3, 4)
    x, y, z = (points_lidar[:, c].astype(np.float32) for c in range(3))
    cols = [((T[r, 0] * x + T[r, 1] * y) + T[r, 2] * z) + T[r, 3] for r in range(3)]
    return np.stack(cols, axis=1).astype(np.float32)


def filter_camera_points(points_lidar: np.ndarray, Tr: np.ndarray, cfg: dict) -> np.ndarray:
    """Steps 1-3: drop non-finite points (before the transform), transform, then keep
    y <= ground_y_max, |x| < crop_abs_x, |z| < crop_abs_z (thresholds as float32). Survivors keep
    their input order. -> (n, 3) float32."""
    pts = np.asarray(points_lidar)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"scan must be (n, >=3), got {pts.shape}")
    xyz = pts[:, :3].astype(np.float32)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    cam = transform_to_camera(xyz, Tr)
    pp = cfg["preprocess"]
    y_max = np.float32(pp["ground_y_max"])
    ax, az = np.float32(pp["crop_abs_x"]), np.float32(pp["crop_abs_z"])
    keep = (cam[:, 1] <= y_max) & (np.abs(cam[:, 0]) < ax) & (np.abs(cam[:, 2]) < az)
    return cam[keep]


def sample_indices(n: int, num_points: int, sample_seed: int, frame_index: int) -> np.ndarray:
    """Step 4: indices into the n survivors, perm[k % n] for k = 0..N-1."""
    if n == 0:
        raise ValueError("empty frame: no point survived preprocessing")
    perm = fisher_yates(n, sample_state(sample_seed, frame_index))
    return perm[np.arange(num_points) % n]


def preprocess(points_lidar: np.ndarray, Tr: np.ndarray, cfg: dict, frame_index: int):
    """The whole of decision 1. Returns (points_cam (N, 3) float32, number of survivors)."""
    cam = filter_camera_points(points_lidar, Tr, cfg)
    idx = sample_indices(len(cam), cfg["num_points"], cfg["sample_seed"], frame_index)
    return cam[idx], len(cam)
