"""SplitMix64, the Fisher-Yates sample and the filters of layer_graph.md decision 1."""
import numpy as np

from dslo_ref.config import get_config
from dslo_ref.preprocess import (SplitMix64, filter_camera_points, fisher_yates, preprocess,
                                 sample_indices, sample_state, splitmix64_stream,
                                 transform_to_camera)

IDENTITY_TR = np.hstack([np.eye(3), np.zeros((3, 1))])


def test_splitmix64_known_outputs():
    # Published outputs of the standard SplitMix64 (Vigna): seed 0 and seed 1234567.
    g = SplitMix64(0)
    assert [g.next() for _ in range(4)] == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4,
                                            0x06C45D188009454F, 0xF88BB8A8724C81EC]
    g = SplitMix64(1234567)
    assert [g.next() for _ in range(2)] == [6457827717110365317, 3203168211198807973]


def test_vectorised_stream_equals_scalar():
    for state in (0, 1, sample_state(7, 3), 2**64 - 5):
        g = SplitMix64(state)
        assert splitmix64_stream(state, 300).tolist() == [g.next() for _ in range(300)]


def test_sample_state():
    assert sample_state(0, 5) == 5
    assert sample_state(3, 2) == 3 * 2**32 + 2


def test_fisher_yates_against_plain_loop():
    for n, state in ((1, 0), (2, 0), (3, 11), (1000, sample_state(2, 9))):
        g = SplitMix64(state)
        perm = list(range(n))
        for i in range(n - 1, 0, -1):
            j = g.next() % (i + 1)
            perm[i], perm[j] = perm[j], perm[i]
        assert fisher_yates(n, state).tolist() == perm


def test_fisher_yates_n3_by_hand():
    r = [SplitMix64(0).next()]           # first draw: i = 2
    g = SplitMix64(0)
    d1, d2 = g.next(), g.next()
    perm = [0, 1, 2]
    j = d1 % 3
    perm[2], perm[j] = perm[j], perm[2]
    j = d2 % 2
    perm[1], perm[j] = perm[j], perm[1]
    assert r[0] == d1
    assert fisher_yates(3, 0).tolist() == perm


def test_sample_cyclic_when_short():
    perm = fisher_yates(5, sample_state(0, 1))
    idx = sample_indices(5, 12, 0, 1)
    assert idx.tolist() == [perm[k % 5] for k in range(12)]
    assert sorted(sample_indices(5, 5, 0, 1).tolist()) == [0, 1, 2, 3, 4]
    assert len(set(sample_indices(100, 40, 0, 0).tolist())) == 40   # no repeats when enough


def test_filters_boundaries_and_non_finite():
    cfg = get_config("small")
    scan = np.array([
        [0.0, 1.1, 0.0, 9.0],        # y == ground_y_max: kept
        [0.0, 1.2, 0.0, 9.0],        # below the ground threshold (y down): dropped
        [30.0, 0.0, 0.0, 9.0],       # |x| == 30: dropped
        [-29.5, 0.0, -29.5, 9.0],    # kept
        [0.0, 0.0, 30.0, 9.0],       # |z| == 30: dropped
        [np.nan, 0.0, 0.0, 9.0],     # non-finite: dropped
        [1.0, np.inf, 0.0, 9.0],     # non-finite: dropped
        [2.0, -5.0, 3.0, np.nan],    # intensity ignored: kept
    ], dtype=np.float32)
    kept = filter_camera_points(scan, IDENTITY_TR, cfg)
    assert kept.tolist() == [[0.0, np.float32(1.1), 0.0], [-29.5, 0.0, -29.5], [2.0, -5.0, 3.0]]


def test_transform_operation_order_float32():
    rng = np.random.default_rng(0)
    Tr = rng.normal(size=(3, 4))
    p = rng.normal(size=(100, 3)).astype(np.float32) * 20
    T = Tr.astype(np.float32)
    got = transform_to_camera(p, Tr)
    for r in range(3):
        expect = ((T[r, 0] * p[:, 0] + T[r, 1] * p[:, 1]) + T[r, 2] * p[:, 2]) + T[r, 3]
        assert np.array_equal(got[:, r], expect)
        assert got.dtype == np.float32


def test_preprocess_end_to_end():
    cfg = get_config("small")
    rng = np.random.default_rng(1)
    scan = rng.uniform(-40, 40, size=(5000, 4)).astype(np.float32)
    pts, kept = preprocess(scan, IDENTITY_TR, cfg, frame_index=3)
    survivors = filter_camera_points(scan, IDENTITY_TR, cfg)
    assert kept == len(survivors)
    assert np.array_equal(pts, survivors[sample_indices(kept, cfg["num_points"], 0, 3)])
    assert pts.shape == (cfg["num_points"], 3) and pts.dtype == np.float32
