"""A 64-beam spinning LiDAR in the manner of the Velodyne HDL-64E, ray cast with Embree.

Velodyne frame: x forward, y left, z up. The HDL-64E has two laser blocks: the upper one covers
about +2 to -8.33 deg in ~1/3 deg steps, the lower one -8.83 to -24.8 deg in ~1/2 deg steps; one
revolution gives ~2000 firings a laser. Motion during the sweep is not simulated (scans are
instantaneous, i.e. already de-skewed).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from .world import REFLECTIVITY, TileMesh


@dataclass(frozen=True)
class SensorModel:
    columns: int = 2000
    min_range: float = 2.5          # closer returns (the ego car) are discarded [m]
    max_range: float = 120.0        # [m]
    range_noise_sigma: float = 0.02 # [m]
    dropout: float = 0.04           # random loss of a return
    azimuth_jitter: float = 0.0005  # per-firing azimuth noise [rad]

    def elevations_rad(self) -> np.ndarray:
        upper = np.linspace(2.0, -8.33, 32)
        lower = np.linspace(-8.83, -24.8, 32)
        return np.deg2rad(np.concatenate([upper, lower]))

    def ray_directions(self, rng: np.random.Generator) -> np.ndarray:
        """Unit directions (64 * columns, 3) in the Velodyne frame, laser-major."""
        el = self.elevations_rad()[:, None]
        az = np.linspace(0.0, 2 * np.pi, self.columns, endpoint=False)[None, :]
        az = az + rng.normal(0.0, self.azimuth_jitter, (el.shape[0], self.columns))
        ce = np.cos(el)
        d = np.stack([ce * np.cos(az), ce * np.sin(az), np.broadcast_to(np.sin(el), az.shape)], -1)
        return d.reshape(-1, 3)


class RayCaster:
    """An Embree scene of one merged mesh (rebuilt by the caller when the tiles change)."""

    def __init__(self, mesh: TileMesh):
        self.scene = rtcs.EmbreeScene()
        self._mesh = TriangleMesh(self.scene, mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32))
        self.material = mesh.material

    def cast(self, origins: np.ndarray, directions: np.ndarray):
        """-> (distance along the unit direction [m], inf on a miss; material index; cos incidence)."""
        res = self.scene.run(np.ascontiguousarray(origins, np.float32),
                             np.ascontiguousarray(directions, np.float32), output=1)
        prim = res["primID"]
        hit = prim >= 0
        t = np.where(hit, res["tfar"], np.inf)
        mat = np.where(hit, self.material[np.maximum(prim, 0)], -1)
        ng = res["Ng"]
        ng_norm = np.linalg.norm(ng, axis=1)
        cos_inc = np.abs((ng * directions).sum(1)) / np.maximum(ng_norm, 1e-12)
        return t, mat, cos_inc


def scan(caster: RayCaster, sensor: SensorModel, T_world_velo: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One revolution from the sensor pose T_world_velo (4x4) -> (n, 4) float32 x, y, z, intensity
    in the Velodyne frame."""
    dirs_velo = sensor.ray_directions(rng)
    R, t = T_world_velo[:3, :3], T_world_velo[:3, 3]
    dirs_world = dirs_velo @ R.T
    origins = np.broadcast_to(t, dirs_world.shape)
    dist, mat, cos_inc = caster.cast(origins, dirs_world)
    keep = np.isfinite(dist) & (dist >= sensor.min_range) & (dist <= sensor.max_range)
    # Weak returns (dark material, grazing incidence, long range) drop out more often.
    refl = np.where(mat >= 0, REFLECTIVITY[np.maximum(mat, 0)], 0.0)
    strength = refl * (0.3 + 0.7 * cos_inc) / (1.0 + (np.minimum(dist, 1e3) / 80.0) ** 2)
    p_drop = sensor.dropout + 0.15 * np.clip(0.05 - strength, 0.0, 0.05) / 0.05
    keep &= rng.uniform(0.0, 1.0, dist.shape) >= p_drop
    r = dist[keep] + rng.normal(0.0, sensor.range_noise_sigma, keep.sum())
    xyz = dirs_velo[keep] * r[:, None]
    intensity = np.clip(refl[keep] * (0.3 + 0.7 * cos_inc[keep]) + rng.normal(0.0, 0.03, keep.sum()), 0.0, 1.0)
    return np.concatenate([xyz, intensity[:, None]], 1).astype(np.float32)
