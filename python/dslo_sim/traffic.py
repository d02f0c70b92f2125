"""Moving cars: driven along the trajectory's centre line, in lanes beside the ego's path.

A car is a pure function of (seed, trajectory): where it starts along the road, its speed (either
direction), its lane and its size, so a frame's traffic depends only on the frame's time and any
frame range gives the same scans. A car drives at constant speed along the road's resampled
centre line (Trajectory, 0.5 m samples), offset sideways by its lane: 2.6-3.4 m either side of
the ego's path, which keeps it clear of the ego (within 1 m of the centre line) and of the
parked cars (beyond road_half_width + 0.9 m); a car that runs off either end of the road is gone.
Cars are boxes of MAT_CAR; their motion during one sweep is not modelled (each frame places them
at the frame's time).
"""
from __future__ import annotations

import numpy as np

from . import geometry
from .world import MAT_CAR, TileMesh, Trajectory

_STEP = 0.5   # Trajectory's resampling step [m]


class Traffic:
    def __init__(self, traj: Trajectory, seed: int, per_km: float):
        self.traj = traj
        length = _STEP * (len(traj.xz) - 1)
        n = int(round(per_km * length / 1000.0))
        rng = np.random.default_rng([int(seed), 6161])
        self.s0 = rng.uniform(0.0, max(length, 1e-9), n)            # arc length at t = 0 [m]
        self.speed = rng.uniform(4.0, 15.0, n) * np.where(rng.uniform(0, 1, n) < 0.5, -1.0, 1.0)
        self.lateral = rng.uniform(2.6, 3.4, n) * np.where(rng.uniform(0, 1, n) < 0.5, -1.0, 1.0)
        self.size = rng.uniform(0, 1, (n, 3))
        self.length = length

    def mesh_at(self, t: float, x: float, z: float, radius: float):
        """The cars within `radius` of (x, z) at time t [s]: (one mesh, their centres (n, 3) in the
        world, the radius of a sphere around each), or None when there is no car."""
        s = self.s0 + self.speed * t
        on_road = (s >= 0.0) & (s <= self.length)
        if not on_road.any():
            return None
        i = np.clip(np.round(s[on_road] / _STEP).astype(np.int64), 0, len(self.traj.xz) - 1)
        tang = self.traj.tangent[i]
        normal = np.stack([-tang[:, 1], tang[:, 0]], 1)
        cxz = self.traj.xz[i] + self.lateral[on_road, None] * normal
        near = np.hypot(cxz[:, 0] - x, cxz[:, 1] - z) <= radius
        if not near.any():
            return None
        cxz, tang, size = cxz[near], tang[near], self.size[on_road][near]
        road = self.traj.road_height[i[near]]
        length, width, height = 3.8 + 1.0 * size[:, 0], 1.65 + 0.25 * size[:, 1], 1.35 + 0.4 * size[:, 2]
        v, f = geometry.boxes(cxz[:, 0], cxz[:, 1], road, np.arctan2(tang[:, 1], tang[:, 0]),
                              length, width, height, base=0.15)
        mesh = TileMesh(v.astype(np.float32), f.astype(np.int32), np.full(len(f), MAT_CAR, np.int8))
        centres = np.stack([cxz[:, 0], -(road + 0.15 + 0.5 * height), cxz[:, 1]], 1)   # world y is down
        return mesh, centres, 0.5 * np.sqrt(length ** 2 + width ** 2 + height ** 2)
