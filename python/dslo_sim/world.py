"""A procedural, seeded urban world laid out along a real trajectory, generated in square tiles.

Everything in a tile is a pure function of (seed, tile index, trajectory): a tile built twice, or
in another order, is the same, so a sequence can be simulated in pieces (``--frames a:b``) and
gives the same scans. Memory stays bounded because only the tiles near the sensor are kept.

Layout, by horizontal distance D [m] from the driven trajectory (the road's centre line):
  D < road_half_width          the road: kept clear
  road_half_width .. +2.2      parked cars along the kerb
  up to the block's setback    trees, poles, fences, clutter (the pavement and front yards)
  setback .. setback + depth   building facades (1 m cells); blocks may be missing: gaps and side
                               streets between them
Ground follows the trajectory's height (camera height above the road subtracted). Off by default
(the world of earlier versions bit for bit), WorldParams.kitti() turns on: ground that is not a
smooth height field (rolling undulation, a cambered road, banks rising beside it), hedges along
the pavement, and moving cars (dslo_sim.traffic, driven by the Simulator).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import geometry

# Material reflectivities (drive the simulated intensity channel).
MAT_GROUND, MAT_BUILDING, MAT_CAR, MAT_TREE, MAT_POLE, MAT_FENCE, MAT_CLUTTER, MAT_FOLIAGE = range(8)
# Foliage (tree crowns, hedges) reflects like tree trunks; the sensor makes its returns porous.
REFLECTIVITY = np.array([0.18, 0.45, 0.85, 0.25, 0.6, 0.5, 0.35, 0.25], dtype=np.float32)


@dataclass(frozen=True)
class WorldParams:
    tile_size: float = 40.0          # [m]
    camera_height: float = 1.65      # camera 0 above the road [m] (KITTI set-up)
    road_half_width: float = 4.0     # clear corridor either side of the trajectory [m]
    block_size: float = 24.0         # building block pitch [m]
    block_presence: float = 0.72     # probability a block is built (else a gap / side street)
    setback_range: tuple = (7.0, 13.0)
    depth_range: tuple = (4.0, 12.0)
    height_range: tuple = (5.0, 20.0)
    facade_cell: float = 1.0         # [m]
    ground_cell: float = 2.0         # [m]
    objects_per_tile: int = 90       # candidate positions for street furniture a tile
    ground_undulation: float = 0.0   # amplitude of the ground's rolling undulation [m]
    road_camber: float = 0.0         # the road falls this much a metre from its centre line
    bank_slope_max: float = 0.0      # ground beside the road rises by up to this a metre (per block)
    hedges: bool = False             # foliage hedges along the pavement
    traffic_per_km: float = 0.0      # moving cars a km of trajectory (dslo_sim.traffic)

    @staticmethod
    def kitti(camera_height: float = 1.65) -> "WorldParams":
        return WorldParams(camera_height=camera_height, ground_undulation=0.06, road_camber=0.02,
                           bank_slope_max=0.04, hedges=True, traffic_per_km=12.0)


def _hash_uniform(seed: int, salt: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Deterministic uniform [0, 1) from integer coordinates (SplitMix64-style mixing)."""
    with np.errstate(over="ignore"):
        z = (np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
             + np.uint64(salt) * np.uint64(0xD1B54A32D192ED03)
             + (np.asarray(a).astype(np.int64).astype(np.uint64) * np.uint64(0xBF58476D1CE4E5B9))
             + (np.asarray(b).astype(np.int64).astype(np.uint64) * np.uint64(0x94D049BB133111EB)))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)


# Where a trajectory drives the same street again (consistent_heights): frames within this
# horizontal distance [m] of each other, this far apart along the path [m], heading the same way
# or the opposite one (|cos| above this); corrected only where such frames disagree in height by
# more than HEIGHT_TOLERANCE [m].
SAME_STREET_RADIUS, SAME_STREET_MIN_ARC, SAME_STREET_MIN_COS = 2.0, 50.0, 0.9
HEIGHT_TOLERANCE = 0.5
# A frame-to-frame height change is at most MAX_GRADE times the horizontal step plus STEP_SLACK
# [m] (a road's grade, and the ground truth's jitter); paths that exceed it by more than
# STEP_TOLERANCE [m] somewhere are corrected.
MAX_GRADE, STEP_SLACK, STEP_TOLERANCE = 0.15, 0.03, 0.05
# A corrected path keeps a ground-truth height step where it agrees with the grade the camera's
# pitch implies within ATTITUDE_GRADE_TOLERANCE of the horizontal step + ATTITUDE_STEP_SLACK [m];
# elsewhere the step is the attitude's.
ATTITUDE_GRADE_TOLERANCE, ATTITUDE_STEP_SLACK = 0.03, 0.01
# Frames moving less than this [m] do not enter the camera's mount pitch (a median).
MOVING_STEP = 0.3
# Trajectory.ground_defects: the sensor's height above the ground off the camera height by more [m].
GROUND_DEFECT_TOLERANCE = 0.65


def attitude_grade(poses_cam: np.ndarray) -> np.ndarray:
    """(n,) the grade [rise / run] along which each camera points: the upward part of its
    optical axis (camera z) over the horizontal part (world y is down)."""
    up = -np.asarray(poses_cam, np.float64)[:, 1, 2]
    return up / np.sqrt(np.maximum(1.0 - up * up, 1e-12))


def consistent_heights(poses_cam: np.ndarray) -> np.ndarray:
    """The camera poses the simulator drives (and writes as the ground truth): ``poses_cam``
    (n, 4, 4), camera 0 in the world, with the heights changed so that where the path drives the
    same street again both passes are on one ground, and every height step agrees with the
    camera's attitude.

    KITTI's ground-truth altitude drifts by metres over a loop (08 passes its frames 79-118 again at
    frames 1760-1795, 0.2-0.7 m to the side and 6 m lower); the world's ground is one height field,
    so there the ground under the sensor took the other pass's height and the sensor rode metres
    above it or under it (Trajectory.ground_defects). KITTI 08's ground truth also climbs 0.18 m
    a frame from its first frame on, through a crawl at 0.02-0.1 m a frame (frames 24-50: 5 m up
    for 1.5 m forward) with the camera level: no road does that. A car moves along its own
    forward axis, so a height step is the horizontal step times the grade the camera's pitch
    gives, plus the camera's mount pitch (the sequence's median difference, ~1 deg on KITTI).
    The new heights h' keep each ground-truth step that agrees with that within
    ATTITUDE_GRADE_TOLERANCE, take the attitude's step elsewhere, and meet, in the
    least-squares sense, one constraint for each pair of frames on the same street
    (SAME_STREET_*; 10x the weight): their height difference is the attitude's grade times how far
    one is ahead of the other along the street (not zero: two passes 2 m apart on a 6 % slope
    differ by 12 cm). Each step's weight falls with its length (1 / sqrt(step + 5 cm)), so a
    loop's mismatch is spread along the path by distance and a standing car does not move up or
    down; the mean height is kept. Rotations and horizontal positions are kept.
    (heights-v2 held the passes at one height and clipped steps to MAX_GRADE: on 00, 02, 05 and
    08 14-24 % of the frames moving more than MOVING_STEP then climbed or fell more than 3 %
    against the camera's pitch and mount, against 1-8 % in the ground truth and 1-4 % here.)
    A path whose passes agree within HEIGHT_TOLERANCE and whose steps stay within the grade (of
    KITTI 00-10: 01, 03, 04, 06, 07, 10) comes back unchanged, so its world is the one of earlier
    versions."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    poses = np.asarray(poses_cam, np.float64)
    out = poses.copy()
    n = len(poses)
    if n < 3:
        return out
    height = -poses[:, 1, 3]                       # world y is down
    xz = poses[:, [0, 2], 3]
    forward = poses[:, [0, 2], 2]                  # camera z axis, horizontal part
    forward = forward / np.maximum(np.linalg.norm(forward, axis=1, keepdims=True), 1e-9)
    run = np.linalg.norm(np.diff(xz, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(run)])
    pairs = np.array(sorted(cKDTree(xz).query_pairs(SAME_STREET_RADIUS)), np.int64).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    same_street = (np.abs(arc[i] - arc[j]) > SAME_STREET_MIN_ARC) & \
                  (np.abs((forward[i] * forward[j]).sum(1)) > SAME_STREET_MIN_COS)
    i, j = i[same_street], j[same_street]
    step = np.diff(height)
    limit = MAX_GRADE * run + STEP_SLACK
    mismatch = np.abs(height[i] - height[j]).max() if len(i) else 0.0
    if mismatch <= HEIGHT_TOLERANCE and (np.abs(step) - limit).max() <= STEP_TOLERANCE:
        return out
    camera_grade = attitude_grade(poses)
    step_grade = 0.5 * (camera_grade[:-1] + camera_grade[1:])
    moving = run > MOVING_STEP
    mount = float(np.median((step / np.maximum(run, 1e-9) - step_grade)[moving])) if moving.any() else 0.0
    grade = camera_grade + mount                   # the road's grade under each frame
    attitude_step = (step_grade + mount) * run
    target = np.where(np.abs(step - attitude_step) <= ATTITUDE_GRADE_TOLERANCE * run + ATTITUDE_STEP_SLACK,
                      step, attitude_step)
    ahead = ((xz[j] - xz[i]) * forward[i]).sum(1)  # how far j is ahead of i along i's heading
    w_step, w_pair, m = 1.0 / np.sqrt(run + 0.05), 10.0, len(i)
    steps = np.arange(n - 1)
    rows = np.concatenate([steps, steps, n - 1 + np.arange(m), n - 1 + np.arange(m),
                           np.full(n, n - 1 + m)])
    cols = np.concatenate([steps + 1, steps, i, j, np.arange(n)])
    vals = np.concatenate([w_step, -w_step, np.full(m, w_pair), np.full(m, -w_pair),
                           np.full(n, 1.0 / n)])
    rhs = np.concatenate([w_step * target, -w_pair * grade[i] * ahead, [height.mean()]])
    A = coo_matrix((vals, (rows, cols)), shape=(n + m, n)).tocsr()
    out[:, 1, 3] = -spsolve((A.T @ A).tocsc(), A.T @ rhs)
    return out


class Trajectory:
    """The driven centre line: horizontal (x, z) resampled every 0.5 m, with road height."""

    def __init__(self, camera_positions_world: np.ndarray, camera_height: float):
        p = np.asarray(camera_positions_world, np.float64)
        # Resample by arc length so nearest-sample distance approximates distance to the polyline.
        seg = np.linalg.norm(np.diff(p[:, [0, 2]], axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        step = 0.5
        s_new = np.arange(0.0, max(s[-1], step) + 1e-9, step) if s[-1] > 0 else np.zeros(1)
        xs = np.interp(s_new, s, p[:, 0]) if s[-1] > 0 else p[:1, 0]
        zs = np.interp(s_new, s, p[:, 2]) if s[-1] > 0 else p[:1, 2]
        ys = np.interp(s_new, s, p[:, 1]) if s[-1] > 0 else p[:1, 1]
        self.xz = np.stack([xs, zs], 1)
        self.road_height = -ys - camera_height   # metres up
        tangent = np.gradient(self.xz, axis=0) if len(self.xz) > 1 else np.array([[0.0, 1.0]])
        norm = np.linalg.norm(tangent, axis=1, keepdims=True)
        self.tangent = np.where(norm > 1e-9, tangent / np.maximum(norm, 1e-9), [[0.0, 1.0]])
        self.tree = cKDTree(self.xz)

    def query(self, x: np.ndarray, z: np.ndarray):
        """Distance to the centre line [m], its nearest sample's index, for points (x, z)."""
        d, i = self.tree.query(np.stack([np.ravel(x), np.ravel(z)], 1), k=1)
        return d.reshape(np.shape(x)), i.reshape(np.shape(x))

    def ground_height(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Road height under (x, z): inverse-distance mix of the 4 nearest centre-line samples."""
        k = min(4, len(self.xz))
        d, i = self.tree.query(np.stack([np.ravel(x), np.ravel(z)], 1), k=k)
        d, i = d.reshape(-1, k), i.reshape(-1, k)
        w = 1.0 / (d + 1.0)
        h = (w * self.road_height[i]).sum(1) / w.sum(1)
        return h.reshape(np.shape(x))

    def ground_defects(self, camera_positions_world: np.ndarray, camera_height: float,
                       tolerance: float = GROUND_DEFECT_TOLERANCE) -> np.ndarray:
        """Indices of the camera positions whose height above ground_height() is off
        camera_height by more than ``tolerance`` [m].

        The ground is one height field, mixed from the nearest centre-line samples; where the
        trajectory passes within a few metres of another part of itself at another height (a
        crossing in KITTI's ground truth, whose altitude drifts by metres over a loop), the mix
        under the sensor takes the other pass's height: the sensor rides metres above the ground
        or below it (KITTI's own poses: 08 frames 1760-1785 and 1833-1837, 02 frames 927-1028). Their
        scans are not realistic. The simulator drives consistent_heights()'s poses, which have
        none on KITTI 00-10 (it warns about any: simulate_sequence)."""
        p = np.asarray(camera_positions_world, np.float64).reshape(-1, 3)
        clearance = -p[:, 1] - self.ground_height(p[:, 0], p[:, 2])   # world y is down
        return np.flatnonzero(np.abs(clearance - camera_height) > tolerance)


@dataclass
class TileMesh:
    vertices: np.ndarray   # (v, 3) float32, world xyz [m]
    faces: np.ndarray      # (f, 3) int32
    material: np.ndarray   # (f,) int8, MAT_*


class TiledWorld:
    def __init__(self, camera_positions_world: np.ndarray, seed: int = 0, params: WorldParams = WorldParams()):
        self.params = params
        self.seed = int(seed)
        self.traj = Trajectory(camera_positions_world, params.camera_height)
        self._cache: dict[tuple[int, int], TileMesh] = {}

    # ---- tile generation -------------------------------------------------------------------
    def tile(self, ix: int, iz: int) -> TileMesh:
        key = (ix, iz)
        if key not in self._cache:
            self._cache[key] = self._build_tile(ix, iz)
        return self._cache[key]

    def drop_tiles_except(self, keep: set) -> None:
        """Bound memory: forget every cached tile not in ``keep``."""
        for key in list(self._cache):
            if key not in keep:
                del self._cache[key]

    def tiles_near(self, x: float, z: float, radius: float) -> list:
        t = self.params.tile_size
        lo_x, hi_x = int(np.floor((x - radius) / t)), int(np.floor((x + radius) / t))
        lo_z, hi_z = int(np.floor((z - radius) / t)), int(np.floor((z + radius) / t))
        out = []
        for ix in range(lo_x, hi_x + 1):
            for iz in range(lo_z, hi_z + 1):
                # Distance from (x, z) to the tile's square.
                dx = max(ix * t - x, 0.0, x - (ix + 1) * t)
                dz = max(iz * t - z, 0.0, z - (iz + 1) * t)
                if dx * dx + dz * dz <= radius * radius:
                    out.append((ix, iz))
        return out

    def _blocks(self, x: np.ndarray, z: np.ndarray):
        """Per-position building block properties: (present, setback, depth, height)."""
        p = self.params
        bx, bz = np.floor(x / p.block_size), np.floor(z / p.block_size)
        u = lambda salt: _hash_uniform(self.seed, salt, bx, bz)
        present = u(1) < p.block_presence
        setback = p.setback_range[0] + u(2) * (p.setback_range[1] - p.setback_range[0])
        depth = p.depth_range[0] + u(3) * (p.depth_range[1] - p.depth_range[0])
        height = p.height_range[0] + u(4) * (p.height_range[1] - p.height_range[0])
        # A lane 2-6 m wide at the block's lower x and lower z edges separates neighbours.
        gap = 2.0 + 4.0 * u(5)
        in_lane = ((x - bx * p.block_size) < gap) | ((z - bz * p.block_size) < gap)
        return present & ~in_lane, setback, depth, height

    def _build_tile(self, ix: int, iz: int) -> TileMesh:
        p = self.params
        x0, z0 = ix * p.tile_size, iz * p.tile_size
        parts = []  # (verts, faces, material)

        # Ground: a height field over the tile, with small bumps off the road.
        g = np.arange(0.0, p.tile_size + 1e-9, p.ground_cell)
        gx, gz = np.meshgrid(x0 + g, z0 + g, indexing="ij")
        gh = self.traj.ground_height(gx, gz)
        dist, _ = self.traj.query(gx, gz)
        bump = 0.08 * (_hash_uniform(self.seed, 11, np.round(gx * 10), np.round(gz * 10)) - 0.5)
        kerb = np.where(dist > p.road_half_width + 1.0, 0.12, 0.0)   # raised pavement
        gh = gh + kerb + np.where(dist > p.road_half_width, bump, 0.0)
        if p.ground_undulation or p.road_camber or p.bank_slope_max:
            gh = gh + self._relief(gx, gz, dist)
        verts, faces = geometry.grid_surface(x0 + g, z0 + g, gh)
        parts.append((verts, faces, MAT_GROUND))

        # Facades: 1 m cells within [setback, setback + depth] of the road, in present blocks.
        c = np.arange(p.facade_cell / 2, p.tile_size, p.facade_cell)
        cx, cz = np.meshgrid(x0 + c, z0 + c, indexing="ij")
        cx, cz = cx.ravel(), cz.ravel()
        d_cell, _ = self.traj.query(cx, cz)
        present, setback, depth, height = self._blocks(cx, cz)
        built = present & (d_cell >= setback) & (d_cell < setback + depth)
        if built.any():
            h0 = self.traj.ground_height(cx[built], cz[built])
            # Facade height varies a little cell to cell (cornices, roofs) around the block's.
            jitter = 0.6 * _hash_uniform(self.seed, 12, np.round(cx[built] * 4), np.round(cz[built] * 4))
            verts, faces = geometry.boxes(cx[built], cz[built], h0 - 0.5, np.zeros(built.sum()),
                                          p.facade_cell, p.facade_cell, height[built] + jitter + 0.5)
            parts.append((verts, faces, MAT_BUILDING))

        # Street furniture at seeded candidate positions, chosen by their distance to the road.
        rng = np.random.default_rng([self.seed, 977, ix + (1 << 30), iz + (1 << 30)])
        n = p.objects_per_tile
        ox = x0 + rng.uniform(0, p.tile_size, n)
        oz = z0 + rng.uniform(0, p.tile_size, n)
        kind_u = rng.uniform(0, 1, n)
        size_u = rng.uniform(0, 1, (n, 4))
        d_obj, i_obj = self.traj.query(ox, oz)
        present_o, setback_o, _, _ = self._blocks(ox, oz)
        limit = np.where(present_o, setback_o, 30.0)
        tang = self.traj.tangent[i_obj]
        road_yaw = np.arctan2(tang[:, 1], tang[:, 0])
        oh = self.traj.ground_height(ox, oz)

        kerb_zone = (d_obj >= p.road_half_width + 0.9) & (d_obj < p.road_half_width + 2.2)
        side_zone = (d_obj >= p.road_half_width + 2.2) & (d_obj < limit - 0.5)
        cars = kerb_zone & (kind_u < 0.7)
        trees = side_zone & (kind_u < 0.35)
        poles = side_zone & (kind_u >= 0.35) & (kind_u < 0.55)
        fences = side_zone & (kind_u >= 0.55) & (kind_u < 0.68)
        clutter = side_zone & (kind_u >= 0.68) & (kind_u < 0.9)
        far_trees = (d_obj >= limit + 14.0) & (kind_u < 0.25)   # vegetation behind the blocks

        if cars.any():
            s = size_u[cars]
            v, f = geometry.boxes(ox[cars], oz[cars], oh[cars], road_yaw[cars] + 0.1 * (s[:, 3] - 0.5),
                                  3.8 + 1.0 * s[:, 0], 1.65 + 0.25 * s[:, 1], 1.35 + 0.4 * s[:, 2], base=0.15)
            parts.append((v, f, MAT_CAR))
        tree_sel = trees | far_trees
        if tree_sel.any():
            s = size_u[tree_sel]
            trunk_h = 1.8 + 1.5 * s[:, 0]
            v, f = geometry.boxes(ox[tree_sel], oz[tree_sel], oh[tree_sel], s[:, 3] * np.pi, 0.35, 0.35, trunk_h + 0.5)
            parts.append((v, f, MAT_TREE))
            crown = 2.5 + 3.0 * s[:, 1]
            v, f = geometry.octahedra(ox[tree_sel], oz[tree_sel], oh[tree_sel], s[:, 3] * np.pi,
                                      crown, crown * (0.8 + 0.4 * s[:, 2]), crown * 1.1, trunk_h - 0.3)
            parts.append((v, f, MAT_FOLIAGE))
        if poles.any():
            s = size_u[poles]
            v, f = geometry.boxes(ox[poles], oz[poles], oh[poles], s[:, 3] * np.pi, 0.2, 0.2, 3.5 + 5.0 * s[:, 0])
            parts.append((v, f, MAT_POLE))
        if fences.any():
            s = size_u[fences]
            v, f = geometry.boxes(ox[fences], oz[fences], oh[fences], road_yaw[fences], 4.0 + 10.0 * s[:, 0],
                                  0.08, 0.9 + 0.8 * s[:, 1])
            parts.append((v, f, MAT_FENCE))
        if clutter.any():
            s = size_u[clutter]
            v, f = geometry.boxes(ox[clutter], oz[clutter], oh[clutter], s[:, 3] * np.pi,
                                  0.4 + 1.6 * s[:, 0], 0.4 + 1.2 * s[:, 1], 0.5 + 1.5 * s[:, 2])
            parts.append((v, f, MAT_CLUTTER))

        hedges = side_zone & (kind_u >= 0.9) if p.hedges else np.zeros(n, bool)
        if hedges.any():
            s = size_u[hedges]
            v, f = geometry.boxes(ox[hedges], oz[hedges], oh[hedges], road_yaw[hedges], 3.0 + 5.0 * s[:, 0],
                                  0.6 + 0.5 * s[:, 1], 0.8 + 0.8 * s[:, 2])
            parts.append((v, f, MAT_FOLIAGE))

        return _merge(parts)

    def _relief(self, x: np.ndarray, z: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """Height added to the ground [m]: a rolling undulation (two seeded waves, 15-40 m), the
        road's camber (falling from the centre line, which stays at the trajectory's height) and
        banks rising beside the road, a slope per building block."""
        p = self.params
        u = lambda salt: float(_hash_uniform(self.seed, salt, np.array(0), np.array(0)))
        h = np.zeros_like(x)
        if p.ground_undulation:
            for salt in (21, 22):
                lx, lz = 15.0 + 25.0 * u(salt), 15.0 + 25.0 * u(salt + 10)
                h += 0.5 * p.ground_undulation * np.sin(2 * np.pi * (x / lx + u(salt + 20))) \
                    * np.sin(2 * np.pi * (z / lz + u(salt + 30)))
        if p.road_camber:
            h -= p.road_camber * np.minimum(dist, p.road_half_width)
        if p.bank_slope_max:
            bx, bz = np.floor(x / p.block_size), np.floor(z / p.block_size)
            slope = p.bank_slope_max * _hash_uniform(self.seed, 23, bx, bz)
            h += slope * np.maximum(dist - (p.road_half_width + 2.5), 0.0)
        return h


def _merge(parts) -> TileMesh:
    verts, faces, mats, offset = [], [], [], 0
    for v, f, m in parts:
        verts.append(v)
        faces.append(f + offset)
        mats.append(np.full(len(f), m, np.int8))
        offset += len(v)
    return TileMesh(np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.int32),
                    np.concatenate(mats))


def merge_tiles(tiles: list) -> TileMesh:
    """One mesh of several tiles (face indices shifted by the vertices before them)."""
    offsets = np.cumsum([0] + [len(t.vertices) for t in tiles[:-1]])
    return TileMesh(np.concatenate([t.vertices for t in tiles]),
                    np.concatenate([t.faces + off for t, off in zip(tiles, offsets)]).astype(np.int32),
                    np.concatenate([t.material for t in tiles]))
