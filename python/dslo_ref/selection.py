"""Point selection in plain torch (CPU and GPU alike): farthest point sampling, kNN and ball
query with the tie rules of docs/layer_graph.md (decisions 2-4), and index gathers.

Shapes: xyz (B, n, 3) float32; indices int64 (B, m) or (B, m, k). Every distance is
geometry.squared_distance, i.e. (dx*dx + dy*dy) + dz*dz with d = query - point.
"""
from __future__ import annotations

import torch

from .geometry import pairwise_squared_distance

# The library's own selection kernels (the `dslo` module, bindings/python), when switched on by
# use_native_selection(): the same indices as the torch code below (tests/python/
# test_selection_native.py checks them on random, tie-heavy and duplicated points), 30-200x
# faster on the CPU. The torch code stays the definition and runs for tensors on other devices.
_native = None


def use_native_selection(enabled: bool = True) -> bool:
    """Route farthest_point_sample, knn and ball_query of CPU tensors to the library's kernels
    (needs `import dslo`: scripts/install_bindings.sh). Returns the previous setting."""
    global _native
    previous = _native is not None
    if enabled:
        import dslo  # ImportError names the missing module: the bindings are not installed
        _native = dslo
    else:
        _native = None
    return previous


def _native_for(t: torch.Tensor):
    """The kernels compute in float32 on the CPU: other tensors take the torch path."""
    return _native if _native is not None and t.device.type == "cpu" and t.dtype == torch.float32 else None


def _points_arg(t: torch.Tensor) -> torch.Tensor:
    return t.detach().contiguous()

# Upper bound on B * queries * points per distance block. On the CPU a block of d2 that stays in
# cache (1 MB) is about twice as fast as one big block; on a GPU large blocks (128 MB) keep the
# launches few while bounding memory. The choice never changes a result.
_BLOCK_ELEMS_CPU = 1 << 18
_BLOCK_ELEMS_GPU = 1 << 25


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, n, C), idx (B, ...) int64 -> (B, ..., C)."""
    B, n, C = x.shape
    flat = idx.reshape(B, -1)
    out = torch.gather(x, 1, flat.unsqueeze(-1).expand(B, flat.shape[1], C))
    return out.reshape(idx.shape + (C,))


@torch.no_grad()  # indices only: no autograd graph (it kept the distance graph alive)
def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Decision 2: min_d2 starts at +inf; the first pick is index 0; each later pick is the index
    with the largest min_d2 after the update by the last pick, lowest index on ties (torch.argmax
    returns the first maximal index). Returns (B, m) int64.
    d2 = (dx*dx + dy*dy) + dz*dz with d = pick - point, on contiguous coordinate planes (the
    in-place steps round exactly like the expression)."""
    B, n, _ = xyz.shape
    if m > n:
        raise ValueError(f"FPS of {m} points from {n}")
    native = _native_for(xyz)
    if native is not None:
        return torch.from_numpy(native.fps(_points_arg(xyz), m, num_threads=torch.get_num_threads()))
    planes = [xyz[..., c].contiguous() for c in range(3)]             # 3 x (B, n)
    idx = torch.zeros(B, m, dtype=torch.long, device=xyz.device)
    min_d2 = torch.full((B, n), float("inf"), dtype=xyz.dtype, device=xyz.device)
    last = torch.zeros(B, 1, dtype=torch.long, device=xyz.device)
    for i in range(1, m):
        dx, dy, dz = (torch.gather(p, 1, last) - p for p in planes)    # (B, n) each
        d2 = dx.mul_(dx).add_(dy.mul_(dy)).add_(dz.mul_(dz))
        torch.minimum(min_d2, d2, out=min_d2)
        last = torch.argmax(min_d2, dim=1, keepdim=True)
        idx[:, i:i + 1] = last
    return idx


def _query_blocks(B: int, m: int, n: int, device: torch.device):
    budget = _BLOCK_ELEMS_CPU if device.type == "cpu" else _BLOCK_ELEMS_GPU
    step = max(1, budget // max(1, B * n))
    for start in range(0, m, step):
        yield start, min(m, start + step)


@torch.no_grad()  # indices only: no autograd graph (it kept the distance graph alive)
def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """Decision 3: the k nearest `points` of every query, ordered by squared distance, then by
    index (a stable sort of d2 in index order). query (B, m, 3), points (B, n, 3) -> (B, m, k).
    When k > n the row is padded with its first (nearest) neighbour."""
    native = _native_for(query) if points.dtype == query.dtype else None
    if native is not None:
        return torch.from_numpy(native.knn(_points_arg(query), _points_arg(points), k,
                                           num_threads=torch.get_num_threads()))
    B, m, _ = query.shape
    n = points.shape[1]
    kk = min(k, n)
    out = []
    for s, e in _query_blocks(B, m, n, query.device):
        d2 = pairwise_squared_distance(query[:, s:e], points)              # (B, e-s, n)
        out.append(_k_smallest_stable(d2, kk))
    idx = torch.cat(out, dim=1)
    if kk < k:
        idx = torch.cat((idx, idx[..., :1].expand(B, m, k - kk)), dim=-1)
    return idx


def _k_smallest_stable(d2: torch.Tensor, k: int) -> torch.Tensor:
    """Indices of the k smallest entries of each row of d2, ordered by (value, index): exactly
    torch.sort(d2, stable=True)[1][..., :k], but through topk, which is much faster on the CPU.
    topk's choice among equal values is unspecified, so (a) the chosen k are re-ordered by
    (value, index), and (b) rows where ties straddle the k-th value (the (k+1)-th smallest value
    equals the k-th) are redone with the full stable sort."""
    n = d2.shape[-1]
    k_probe = min(k + 1, n)
    vals, idx = torch.topk(d2, k_probe, dim=-1, largest=False, sorted=True)
    if k_probe > k:
        straddle = vals[..., k] == vals[..., k - 1]
        vals, idx = vals[..., :k], idx[..., :k]
    else:
        straddle = None
    idx, by_index = torch.sort(idx, dim=-1)                    # index order ...
    vals = torch.gather(vals, -1, by_index)
    order = torch.sort(vals, dim=-1, stable=True)[1]           # ... then stable by value
    idx = torch.gather(idx, -1, order)
    if straddle is not None and bool(straddle.any()):
        rows = straddle.nonzero(as_tuple=True)
        idx[rows] = torch.sort(d2[rows], dim=-1, stable=True)[1][..., :k]
    return idx


@torch.no_grad()  # indices only: no autograd graph (it kept the distance graph alive)
def ball_query(query: torch.Tensor, points: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """Decision 4 (PointNet++ semantics): the first k points in index order with d2 <= r*r
    (r and r*r in float32); a short group is padded with its first member; a group with no member
    is filled with the nearest point (lowest index on ties). -> (B, m, k) int64."""
    native = _native_for(query) if points.dtype == query.dtype else None
    if native is not None:
        return torch.from_numpy(native.ball_query(_points_arg(query), _points_arg(points), radius, k,
                                                  num_threads=torch.get_num_threads()))
    B, m, _ = query.shape
    n = points.shape[1]
    r = torch.tensor(radius, dtype=torch.float32)
    r2 = (r * r).to(query.device)
    out = []
    for s, e in _query_blocks(B, m, n, query.device):
        d2 = pairwise_squared_distance(query[:, s:e], points)              # (B, e-s, n)
        inside = d2 <= r2
        index = torch.arange(n, device=query.device).expand_as(d2)
        # Members keep their index as sort key, non-members sort after every member.
        key = torch.where(inside, index, torch.full_like(index, n))
        first, _ = torch.sort(key, dim=-1)
        first = first[..., :min(k, n)]
        if k > n:
            first = torch.cat((first, first.new_full(first.shape[:-1] + (k - n,), n)), dim=-1)
        count = inside.sum(dim=-1, keepdim=True)                              # (B, e-s, 1)
        nearest = torch.argmin(d2, dim=-1, keepdim=True)
        head = torch.where(count > 0, first[..., :1], nearest)
        slot = torch.arange(k, device=query.device)
        group = torch.where(slot < count, first, head.expand_as(first))
        out.append(group)
    return torch.cat(out, dim=1)


def group(points: torch.Tensor, query: torch.Tensor, k: int, grouping: str, radius: float):
    """The grouping of a pyramid level: kNN or ball query of `query` in `points`."""
    if grouping == "knn":
        return knn(query, points, k)
    if grouping == "ball":
        return ball_query(query, points, radius, k)
    raise ValueError(f"unknown grouping {grouping!r}")
