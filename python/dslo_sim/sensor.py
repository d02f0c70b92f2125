"""A 64-beam spinning LiDAR in the manner of the Velodyne HDL-64E, ray cast with Embree.

Velodyne frame: x forward, y left, z up. The HDL-64E has two laser blocks: the upper one covers
about +2 to -8.33 deg in ~1/3 deg steps, the lower one -8.83 to -24.8 deg in ~1/2 deg steps; one
revolution gives ~2000 firings a laser.

By default a scan is instantaneous (already de-skewed) and every laser is alike. What real scans
have beyond that is switched on by the fields after `azimuth_jitter` (all off by default, so the
default scans are those of earlier versions bit for bit); SensorModel.kitti() turns them all on:
- motion distortion: the sensor spins once a scan_period, each column fired at its own time along
  the trajectory and its point given in the sensor frame of that moment (KITTI's scans are not
  de-skewed). The frame's pose is the sensor's at the forward-facing column (azimuth 0); columns
  to its left came before, to its right after (clockwise spin seen from above), the rear ones
  half a period away. This is the convention of src/refine/deskew.cpp.
- lasers that differ: per-laser range noise (a log-normal factor), per-laser extra dropout and a
  per-laser elevation calibration residual (the ray goes out at the true angle, the point is
  reported along the nominal one), fixed for a sensor unit (its seed).
- porous foliage: a return from a tree crown lies some way inside it, and more of them drop out.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh
from scipy.spatial.transform import Rotation

from .world import MAT_FOLIAGE, REFLECTIVITY, TileMesh


@dataclass(frozen=True)
class SensorModel:
    columns: int = 2000
    min_range: float = 2.5          # closer returns (the ego car) are discarded [m]
    max_range: float = 120.0        # [m]
    range_noise_sigma: float = 0.02 # [m]
    dropout: float = 0.04           # random loss of a return
    azimuth_jitter: float = 0.0005  # per-firing azimuth noise [rad]
    motion_distortion: bool = False # each column at its own time along the trajectory
    scan_period: float = 0.1        # [s] one revolution (10 Hz)
    clockwise: bool = True          # spin seen from above (Velodynes spin clockwise)
    beam_noise_spread: float = 0.0  # s.d. of log(per-laser range noise factor)
    beam_dropout_max: float = 0.0   # per-laser extra dropout, uniform in [0, this]
    elevation_error_deg: float = 0.0  # s.d. of the per-laser elevation residual [deg]
    foliage_depth: float = 0.0      # mean depth of a return inside a tree crown [m] (exponential)
    foliage_dropout: float = 0.0    # extra dropout of returns from tree crowns and hedges

    @staticmethod
    def kitti() -> "SensorModel":
        """Everything on, at plausible HDL-64E values."""
        return SensorModel(motion_distortion=True, beam_noise_spread=0.35, beam_dropout_max=0.06,
                           elevation_error_deg=0.04, foliage_depth=0.35, foliage_dropout=0.25)

    def randomized(self, rng: np.random.Generator) -> "SensorModel":
        """This model with its noise and dropout drawn around their values (training variety)."""
        return replace(self, range_noise_sigma=float(rng.uniform(0.01, 0.04)),
                       dropout=float(rng.uniform(0.0, 0.12)),
                       beam_noise_spread=float(rng.uniform(0.0, 0.5)) if self.beam_noise_spread else 0.0,
                       foliage_depth=float(rng.uniform(0.15, 0.6)) if self.foliage_depth else 0.0)

    def elevations_rad(self) -> np.ndarray:
        upper = np.linspace(2.0, -8.33, 32)
        lower = np.linspace(-8.83, -24.8, 32)
        return np.deg2rad(np.concatenate([upper, lower]))

    def column_azimuths(self) -> np.ndarray:
        return np.linspace(0.0, 2 * np.pi, self.columns, endpoint=False)

    def ray_directions(self, rng: np.random.Generator, elevation_offsets=None) -> np.ndarray:
        """Unit directions (64 * columns, 3) in the Velodyne frame, laser-major; with
        elevation_offsets (64,) [rad] the lasers' true elevations (the same jitter draws)."""
        el = self.elevations_rad()[:, None]
        az = self.column_azimuths()[None, :]
        az = az + rng.normal(0.0, self.azimuth_jitter, (el.shape[0], self.columns))
        return _directions(el, az), (None if elevation_offsets is None else
                                     _directions(el + np.asarray(elevation_offsets)[:, None], az))

    def column_times(self) -> np.ndarray:
        """Each column's firing time as a fraction of scan_period in [-0.5, 0.5), 0 at the
        forward-facing column (src/refine/deskew.cpp's scan_time)."""
        d = np.remainder(self.column_azimuths() + np.pi, 2 * np.pi) - np.pi     # [-pi, pi)
        s = (-d if self.clockwise else d) / (2 * np.pi)
        return np.where(s >= 0.5, s - 1.0, s)


def _directions(el: np.ndarray, az: np.ndarray) -> np.ndarray:
    ce = np.cos(el)
    d = np.stack([ce * np.cos(az), ce * np.sin(az), np.broadcast_to(np.sin(el), az.shape)], -1)
    return d.reshape(-1, 3)


@dataclass(frozen=True)
class LaserUnit:
    """What makes one sensor's 64 lasers differ (drawn once for a unit from its seed)."""
    noise_factor: np.ndarray     # (64,) multiplies range_noise_sigma
    extra_dropout: np.ndarray    # (64,)
    elevation_offset: np.ndarray # (64,) [rad]: true minus nominal elevation

    @staticmethod
    def draw(sensor: SensorModel, rng: np.random.Generator) -> "LaserUnit":
        n = len(sensor.elevations_rad())
        return LaserUnit(np.exp(rng.normal(0.0, sensor.beam_noise_spread, n)),
                         rng.uniform(0.0, sensor.beam_dropout_max, n),
                         np.deg2rad(rng.normal(0.0, sensor.elevation_error_deg, n)))

    @property
    def alike(self) -> bool:
        return not (np.any(self.noise_factor != 1.0) or np.any(self.extra_dropout)
                    or np.any(self.elevation_offset))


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


def scan(caster: RayCaster, sensor: SensorModel, T_world_velo: np.ndarray, rng: np.random.Generator,
         motion=None, lasers: LaserUnit | None = None, dynamic=None) -> np.ndarray:
    """One revolution from the sensor pose T_world_velo (4x4) -> (n, 4) float32 x, y, z, intensity
    in the Velodyne frame.

    motion: (rotation vector (3,), translation (3,)) of the sensor over one scan_period, in its own
    frame at the frame's pose; used when sensor.motion_distortion. lasers: the unit's per-laser
    differences (None: all alike). dynamic: (RayCaster, columns (C,) bool): a second scene (moving
    objects at this frame's time) and the columns that can see it; the nearer hit counts."""
    offsets = None if lasers is None or not np.any(lasers.elevation_offset) else lasers.elevation_offset
    dirs_velo, dirs_true = sensor.ray_directions(rng, offsets)
    if dirs_true is None:
        dirs_true = dirs_velo
    R, t = T_world_velo[:3, :3], T_world_velo[:3, 3]
    n_lasers = len(sensor.elevations_rad())
    if sensor.motion_distortion and motion is not None:
        # Column c fires at s_c * period: the sensor is at T_world_velo * (Exp(s_c w), s_c v)
        # (rotation and translation interpolated separately: one scan's motion is small).
        s_col = sensor.column_times()
        R_col = R @ Rotation.from_rotvec(s_col[:, None] * np.asarray(motion[0])[None]).as_matrix()  # (C, 3, 3)
        d = dirs_true.reshape(n_lasers, sensor.columns, 3).transpose(1, 0, 2)                     # (C, L, 3)
        dirs_world = np.matmul(d, R_col.transpose(0, 2, 1)).transpose(1, 0, 2).reshape(-1, 3)
        origins_col = t[None] + (s_col[:, None] * np.asarray(motion[1])[None]) @ R.T              # (C, 3)
        origins = np.broadcast_to(origins_col[None], (n_lasers, sensor.columns, 3)).reshape(-1, 3)
    else:
        dirs_world = dirs_true @ R.T
        origins = np.broadcast_to(t, dirs_world.shape)
    dist, mat, cos_inc = caster.cast(origins, dirs_world)
    if dynamic is not None and dynamic[1].any():
        rays = np.flatnonzero(np.tile(dynamic[1], n_lasers))
        d2, m2, c2 = dynamic[0].cast(origins[rays], dirs_world[rays])
        nearer = d2 < dist[rays]
        hit = rays[nearer]
        dist[hit], mat[hit], cos_inc[hit] = d2[nearer], m2[nearer], c2[nearer]
    laser = np.repeat(np.arange(n_lasers), sensor.columns)
    if sensor.foliage_depth > 0 or sensor.foliage_dropout > 0:
        leaf = mat == MAT_FOLIAGE
        depth = np.minimum(rng.exponential(max(sensor.foliage_depth, 1e-9), dist.shape), 4.0 * sensor.foliage_depth)
        dist = np.where(leaf, dist + depth, dist)
    keep = np.isfinite(dist) & (dist >= sensor.min_range) & (dist <= sensor.max_range)
    # Weak returns (dark material, grazing incidence, long range) drop out more often.
    refl = np.where(mat >= 0, REFLECTIVITY[np.maximum(mat, 0)], 0.0)
    strength = refl * (0.3 + 0.7 * cos_inc) / (1.0 + (np.minimum(dist, 1e3) / 80.0) ** 2)
    p_drop = sensor.dropout + 0.15 * np.clip(0.05 - strength, 0.0, 0.05) / 0.05
    if lasers is not None and np.any(lasers.extra_dropout):
        p_drop = p_drop + lasers.extra_dropout[laser]
    if sensor.foliage_dropout > 0:
        p_drop = p_drop + np.where(mat == MAT_FOLIAGE, sensor.foliage_dropout, 0.0)
    keep &= rng.uniform(0.0, 1.0, dist.shape) >= p_drop
    sigma = sensor.range_noise_sigma
    if lasers is not None and np.any(lasers.noise_factor != 1.0):
        sigma = sigma * lasers.noise_factor[laser[keep]]
    r = dist[keep] + rng.normal(0.0, 1.0, keep.sum()) * sigma
    xyz = dirs_velo[keep] * r[:, None]
    intensity = np.clip(refl[keep] * (0.3 + 0.7 * cos_inc[keep]) + rng.normal(0.0, 0.03, keep.sum()), 0.0, 1.0)
    return np.concatenate([xyz, intensity[:, None]], 1).astype(np.float32)
