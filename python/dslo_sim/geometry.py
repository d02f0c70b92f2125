"""Triangle-mesh primitives for the procedural world, vectorised over many objects.

World frame = KITTI camera 0 at frame 0: x right, y down, z forward. Objects stand on the ground,
so they are described by a horizontal centre (x, z), the ground height ``h`` (metres *up*, h = -y),
a yaw about the vertical axis [rad] and their size [m].
"""
from __future__ import annotations

import numpy as np

# The 12 triangles of a box whose 8 corners are ordered by bits (bit0: +length, bit1: +width,
# bit2: top).  Winding does not matter to the ray caster (it hits both sides).
_BOX_FACES = np.array([
    [0, 1, 3], [0, 3, 2],  # bottom
    [4, 6, 7], [4, 7, 5],  # top
    [0, 4, 5], [0, 5, 1],  # -width side
    [2, 3, 7], [2, 7, 6],  # +width side
    [0, 2, 6], [0, 6, 4],  # -length end
    [1, 5, 7], [1, 7, 3],  # +length end
], dtype=np.int64)

# Octahedron (tree crowns): vertices +-a, +-b, +-c along (length, width, height).
_OCTA_FACES = np.array([
    [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
    [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
], dtype=np.int64)


def _to_world(local_lwh: np.ndarray, cx, cz, h0, yaw) -> np.ndarray:
    """Local (length, width, up) offsets (n, v, 3) of objects at (cx, cz, h0, yaw) -> world xyz."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    lx, ly, lh = local_lwh[..., 0], local_lwh[..., 1], local_lwh[..., 2]
    # Length axis along (cos yaw, sin yaw) in the (x, z) plane, width axis perpendicular to it.
    wx = cx[:, None] + c * lx - s * ly
    wz = cz[:, None] + s * lx + c * ly
    wy = -(h0[:, None] + lh)
    return np.stack([wx, wy, wz], axis=-1)


def boxes(cx, cz, h0, yaw, length, width, height, base=None):
    """n oriented boxes standing on h0 (bottom at h0 + base) -> (vertices (8n, 3), faces (12n, 3))."""
    cx, cz, h0, yaw = (np.asarray(a, np.float64).reshape(-1) for a in (cx, cz, h0, yaw))
    n = cx.size
    length, width, height = (np.broadcast_to(np.asarray(a, np.float64), (n,)) for a in (length, width, height))
    base = np.zeros(n) if base is None else np.broadcast_to(np.asarray(base, np.float64), (n,))
    bits = np.arange(8)
    sx = np.where(bits & 1, 0.5, -0.5)
    sy = np.where(bits & 2, 0.5, -0.5)
    top = (bits & 4) > 0
    local = np.empty((n, 8, 3))
    local[..., 0] = sx[None] * length[:, None]
    local[..., 1] = sy[None] * width[:, None]
    local[..., 2] = base[:, None] + np.where(top[None], height[:, None], 0.0)
    verts = _to_world(local, cx, cz, h0, yaw).reshape(-1, 3)
    faces = (_BOX_FACES[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
    return verts, faces


def octahedra(cx, cz, h0, yaw, length, width, height, base):
    """n octahedra spanning [base, base + height] above h0 -> (vertices (6n, 3), faces (8n, 3))."""
    cx, cz, h0, yaw = (np.asarray(a, np.float64).reshape(-1) for a in (cx, cz, h0, yaw))
    n = cx.size
    length, width, height, base = (np.broadcast_to(np.asarray(a, np.float64), (n,)) for a in (length, width, height, base))
    local = np.zeros((n, 6, 3))
    mid = base + 0.5 * height
    local[:, :, 2] = mid[:, None]
    local[:, 0, 0], local[:, 1, 0] = 0.5 * length, -0.5 * length
    local[:, 2, 1], local[:, 3, 1] = 0.5 * width, -0.5 * width
    local[:, 4, 2], local[:, 5, 2] = base + height, base
    verts = _to_world(local, cx, cz, h0, yaw).reshape(-1, 3)
    faces = (_OCTA_FACES[None] + 6 * np.arange(n)[:, None, None]).reshape(-1, 3)
    return verts, faces


def grid_surface(xs: np.ndarray, zs: np.ndarray, heights: np.ndarray):
    """Height field over the grid xs (nx) x zs (nz), heights (nx, nz) metres up -> (verts, faces)."""
    nx, nz = xs.size, zs.size
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    verts = np.stack([gx, -heights, gz], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(nz - 1), indexing="ij")
    v00 = (i * nz + j).reshape(-1)
    v10, v01, v11 = v00 + nz, v00 + 1, v00 + nz + 1
    faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
    return verts, faces
