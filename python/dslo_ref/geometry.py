"""Poses and point arithmetic written out element by element, in the operation order of
docs/layer_graph.md "Numeric conventions", so the C++ engine can reproduce them bit for bit.
No matmul for 3x3 transforms, no |a|^2 + |b|^2 - 2ab for distances.

Quaternions are (..., 4) tensors (w, x, y, z); translations (..., 3); points (..., n, 3).
"""
from __future__ import annotations

import torch


def squared_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """d2 = (dx*dx + dy*dy) + dz*dz with d = a - b, broadcasting a (..., 3) against b (..., 3)."""
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    dz = a[..., 2] - b[..., 2]
    return (dx * dx + dy * dy) + dz * dz


def pairwise_squared_distance(query: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """d2[b, i, j] = (dx*dx + dy*dy) + dz*dz with d = query[b, i] - points[b, j], for query
    (B, m, 3) and points (B, n, 3) -> (B, m, n). Same values as squared_distance; the in-place
    steps only save memory traffic (each still rounds once, in the same order)."""
    def comp(c):
        return query[..., c].contiguous().unsqueeze(-1) - points[..., c].contiguous().unsqueeze(-2)
    d2 = comp(0)
    d2.mul_(d2)
    dy = comp(1)
    d2.add_(dy.mul_(dy))
    dz = comp(2)
    return d2.add_(dz.mul_(dz))


def norm_from_d2(d2: torch.Tensor) -> torch.Tensor:
    """|v| = sqrt(d2), exactly (no epsilon) in the forward pass; the gradient at d2 == 0 (a point
    paired with itself) is 0 instead of sqrt's infinite slope, so training never sees a NaN."""
    positive = d2 > 0
    safe = torch.where(positive, d2, torch.ones_like(d2))
    return torch.where(positive, torch.sqrt(safe), torch.zeros_like(d2))


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """q / sqrt((w*w + x*x) + (y*y + z*z))."""
    w, x, y, z = q.unbind(-1)
    n = torch.sqrt((w * w + x * x) + (y * y + z * z))
    return q / n.unsqueeze(-1)


def quat_mul(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product (w1, v1) * (w2, v2) = (w1 w2 - v1.v2, w1 v2 + w2 v1 + v1 x v2)."""
    w1, x1, y1, z1 = q1.unbind(-1)
    w2, x2, y2, z2 = q2.unbind(-1)
    w = w1 * w2 - ((x1 * x2 + y1 * y2) + z1 * z2)
    x = (w1 * x2 + w2 * x1) + (y1 * z2 - z1 * y2)
    y = (w1 * y2 + w2 * y1) + (z1 * x2 - x1 * z2)
    z = (w1 * z2 + w2 * z1) + (x1 * y2 - y1 * x2)
    return torch.stack((w, x, y, z), dim=-1)


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrix (..., 3, 3) of a unit quaternion, the formula of layer_graph.md."""
    w, x, y, z = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def transform_points(R: torch.Tensor, t: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """y_r = ((R_r0*x + R_r1*y) + R_r2*z) + t_r for points p (B, n, 3), R (B, 3, 3), t (B, 3)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    out = []
    for r in range(3):
        m0 = R[..., r, 0].unsqueeze(-1)
        m1 = R[..., r, 1].unsqueeze(-1)
        m2 = R[..., r, 2].unsqueeze(-1)
        out.append(((m0 * x + m1 * y) + m2 * z) + t[..., r].unsqueeze(-1))
    return torch.stack(out, dim=-1)


def rotate_vector(R: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R v for v (B, 3), same operation order as transform_points without the translation."""
    out = [(R[..., r, 0] * v[..., 0] + R[..., r, 1] * v[..., 1]) + R[..., r, 2] * v[..., 2]
           for r in range(3)]
    return torch.stack(out, dim=-1)


def warp(p: torch.Tensor, q: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """warp(x; q, t) = R(q) x + t for points p (B, n, 3)."""
    return transform_points(quat_to_matrix(q), t, p)


def compose_residual(q_d: torch.Tensor, t_d: torch.Tensor, q_c: torch.Tensor, t_c: torch.Tensor):
    """docs/network.md "Pose head": q = normalize(q_d * q_c), t = R(q_d) t_c + t_d."""
    q = quat_normalize(quat_mul(q_d, q_c))
    t = rotate_vector(quat_to_matrix(q_d), t_c) + t_d
    return q, t


def pose_to_matrix(q: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """4x4 homogeneous matrix (..., 4, 4) of (q, t) (same dtype as q)."""
    R = quat_to_matrix(q)
    top = torch.cat((R, t.unsqueeze(-1)), dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=q.dtype, device=q.device)
    bottom[..., 0, 3] = 1
    return torch.cat((top, bottom), dim=-2)


def identity_pose(batch: int, dtype=torch.float32, device=None):
    q = torch.zeros(batch, 4, dtype=dtype, device=device)
    q[:, 0] = 1
    return q, torch.zeros(batch, 3, dtype=dtype, device=device)
