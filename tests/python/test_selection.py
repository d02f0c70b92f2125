"""FPS, kNN and ball query: tie rules on small hand-made cases (layer_graph.md decisions 2-4),
and the fast kNN path against the full stable sort."""
import torch

from dslo_ref.geometry import squared_distance
from dslo_ref.selection import ball_query, farthest_point_sample, gather_points, knn


def pts(*rows):
    return torch.tensor([rows], dtype=torch.float32)


def test_fps_largest_min_distance():
    x = pts((0, 0, 0), (1, 0, 0), (3, 0, 0), (10, 0, 0))
    # 0 first; 10 is farthest; then min distances: 1 -> 1, 3 -> 3: index 2.
    assert farthest_point_sample(x, 3).tolist() == [[0, 3, 2]]


def test_fps_ties_take_lowest_index():
    x = pts((0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0))
    assert farthest_point_sample(x, 4).tolist() == [[0, 1, 2, 3]]
    x = pts((0, 0, 0), (0, -2, 0), (2, 0, 0), (0, 0, 2))
    # 1, 2, 3 all at d2 = 4 from 0: 1; then 2 and 3 at min d2 = 4 (to 0) vs 8 (to 1): 2, then 3.
    assert farthest_point_sample(x, 4).tolist() == [[0, 1, 2, 3]]


def test_fps_duplicates_and_batch():
    # Picked points are not excluded: once every min_d2 is 0 (only duplicates left), the
    # largest is 0 everywhere and the lowest index, 0, is picked again (layer_graph Amendments).
    x = torch.cat([pts((0, 0, 0), (0, 0, 0), (5, 0, 0)), pts((5, 0, 0), (0, 0, 0), (0, 0, 0))])
    assert farthest_point_sample(x, 3).tolist() == [[0, 2, 0], [0, 1, 0]]
    x = pts((0, 0, 0), (4, 0, 0), (4, 0, 0), (1, 0, 0))
    assert farthest_point_sample(x, 4).tolist() == [[0, 1, 3, 0]]


def test_knn_orders_by_distance_then_index():
    q = pts((0, 0, 0))
    p = pts((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, 0, 0.5), (2, 0, 0))
    assert knn(q, p, 4).tolist() == [[[3, 0, 1, 2]]]


def test_knn_query_in_set_and_duplicates():
    p = pts((1, 1, 1), (0, 0, 0), (1, 1, 1), (3, 0, 0))
    # Query = point 2; its duplicate 0 has the lower index, so it comes first (decision 3).
    assert knn(p[:, 2:3], p, 3).tolist() == [[[0, 2, 1]]]
    # Query = point 0: itself first.
    assert knn(p[:, 0:1], p, 2).tolist() == [[[0, 2]]]


def test_knn_pads_with_first_when_k_exceeds_set():
    p = pts((0, 0, 0), (1, 0, 0))
    assert knn(pts((0.9, 0, 0)), p, 4).tolist() == [[[1, 0, 1, 1]]]


def test_knn_fast_path_equals_stable_sort_on_heavy_ties():
    g = torch.Generator().manual_seed(0)
    for k in (1, 4, 9, 16):
        p = torch.randint(0, 3, (2, 300, 3), generator=g).float()     # many exact ties
        q = torch.randint(0, 3, (2, 50, 3), generator=g).float()
        d2 = squared_distance(q[:, :, None], p[:, None])
        expect = torch.sort(d2, dim=-1, stable=True)[1][..., :k]
        assert torch.equal(knn(q, p, k), expect)
    p, q = torch.randn(1, 2000, 3, generator=g), torch.randn(1, 500, 3, generator=g)
    d2 = squared_distance(q[:, :, None], p[:, None])
    assert torch.equal(knn(q, p, 32), torch.sort(d2, dim=-1, stable=True)[1][..., :32])


def test_ball_query_first_in_index_order_padded_with_first():
    p = pts((3, 0, 0), (0.5, 0, 0), (0.1, 0, 0), (0, 0.9, 0), (0, 0, 1.0))
    # Members within r = 1 (d2 <= 1): 1, 2, 3, 4 in index order (not by distance).
    assert ball_query(pts((0, 0, 0)), p, 1.0, 3).tolist() == [[[1, 2, 3]]]
    # Short group: members 1, 2 (r = 0.6), padded with the first member.
    assert ball_query(pts((0, 0, 0)), p, 0.6, 4).tolist() == [[[1, 2, 1, 1]]]
    # No member: filled with the nearest point.
    assert ball_query(pts((2.5, 0, 0)), p, 0.1, 2).tolist() == [[[0, 0]]]


def test_gather_points():
    x = torch.arange(12, dtype=torch.float32).reshape(1, 4, 3)
    idx = torch.tensor([[[3, 0], [1, 1]]])
    assert gather_points(x, idx)[0, 0, 0].tolist() == [9, 10, 11]
    assert gather_points(x, idx).shape == (1, 2, 2, 3)


def test_selections_keep_no_autograd_graph():
    # Queries that require grad (the trainer's warped points) must not make the selections hold
    # a graph: the indices carry none, and a kept distance graph leaked ~45 MB a batch.
    gen = torch.Generator().manual_seed(3)
    pts = torch.randn(1, 64, 3, generator=gen, requires_grad=True)
    query = pts[:, :16] * 1.0
    for idx in (farthest_point_sample(pts, 8), knn(query, pts, 4), ball_query(query, pts, 0.5, 4)):
        assert idx.grad_fn is None and not idx.requires_grad
