"""The committed golden vectors: integrity, the invariants they must show, and bit-for-bit
regeneration (or, on another torch / CPU kernel path, agreement within a tolerance)."""
import hashlib
import json
import os

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import load_file

from conftest import DATA
from dslo_ref import golden
from dslo_ref.preprocess import preprocess
from dslo_ref.weights import read_weights

SHA = json.load(open(os.path.join(DATA, "golden_sha256.json")))


def sha256(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_committed_files_match_their_hashes():
    for name, digest in SHA["sha256"].items():
        assert sha256(os.path.join(DATA, name)) == digest, name


@pytest.mark.parametrize("config", ["small", "full"])
def test_invariants(config):
    g = load_file(os.path.join(DATA, f"golden_{config}.safetensors"))
    for t in (1, 2, 3):
        for level in ("l3", "l2", "l1", "l0"):
            for part in ("q", "t"):
                name = f"f{t}.pose.{level}.{part}"
                # reuse_pyramid off: the pyramid is deterministic, so the poses are identical.
                assert np.array_equal(g[name], g["reuse_off." + name]), name
        assert g[f"seqinit_off.f{t}.init_coarse"][0] == 1
        assert g[f"f{t}.init_coarse"][0] == (1 if t == 1 else 0)
        np.testing.assert_allclose(np.linalg.norm(g[f"f{t}.pose.l0.q"]), 1.0, atol=1e-6)
    # The first pair is the same graph in every variant.
    for v in ("seqinit_off", "temporal_off", "relay_nearest"):
        assert np.array_equal(g["f1.pose.l0.q"], g[f"{v}.f1.pose.l0.q"])
        assert not np.array_equal(g["f2.pose.l0.q"], g[f"{v}.f2.pose.l0.q"])
    with safe_open(os.path.join(DATA, f"golden_{config}.safetensors"), "np") as f:
        meta = f.metadata()
    assert meta["weights_sha256"] == SHA["sha256"][meta["weights"]]
    _, cfg, _ = read_weights(os.path.join(DATA, meta["weights"]))
    assert json.loads(meta["config"]) == cfg


def test_preprocessed_points_follow_from_the_scans():
    scans = load_file(os.path.join(DATA, "golden_scans.safetensors"))
    for config in ("small", "full"):
        g = load_file(os.path.join(DATA, f"golden_{config}.safetensors"))
        _, cfg, _ = read_weights(os.path.join(DATA, f"golden_{config}_weights.safetensors"))
        for t in range(4):
            pts, kept = preprocess(scans[f"f{t}.scan"], scans["Tr"], cfg, t)
            assert np.array_equal(pts, g[f"f{t}.preprocessed"])
            assert kept == g[f"f{t}.points_kept"][0]


def test_small_stage_file_is_consistent():
    g = load_file(os.path.join(DATA, "golden_small.safetensors"))
    # Level 0's centroids are the FPS picks of the preprocessed points.
    assert np.array_equal(g["f1.pyramid.l0.xyz"], g["f1.preprocessed"][g["f1.pyramid.l0.fps_idx"]])
    assert g["f1.pyramid.l0.fps_idx"][0] == 0
    assert not g["f1.relay.cell"].any() and g["f2.relay.cell"].any()   # zero state on pair 1


# Regeneration on another kernel path. The environment key of golden_sha256.json (torch, numpy,
# CPU capability, threads) does not name everything the bits depend on: on a CPU with AMX and a
# 480 MiB L3, with that key unchanged, the CPU kernels take another path and the features and
# poses come out with other last bits (worst measured: 5.6e-7 of the tensor's largest magnitude,
# f1.mask.l1 of the small config). So bit equality is checked first and, where it does not hold,
# the outputs are compared as follows:
#  - every int32 tensor (FPS, grouping, kNN, relay and upconv indices, counts, flags) and the
#    preprocessed points exactly: the C++ parity test (tests/engine/test_parity.cpp) asserts
#    every index exact against these files, and selection on the same float32 inputs is exact;
#  - every other float32 tensor (features, poses, T matrices) within
#    max |new - old| <= FLOAT_TOL * max |old| over the tensor: the "about 1e-5 relative" of a
#    different summation order that tests/data/README.md states, relative to the tensor's scale
#    (elementwise relative error is meaningless for entries near zero, and an absolute floor of
#    1e-5 would let a 2 cm translation move by 0.05 %).
FLOAT_TOL = 1e-5
# Metadata that follows the bits: the environment and the CRC-32 of the data section.
VOLATILE_META = frozenset(golden.environment()) | {"dslo_checksum"}


def _stable_meta(meta):
    return {k: v for k, v in (meta or {}).items() if k not in VOLATILE_META}


def _read(path):
    with safe_open(path, "np") as f:
        return {name: f.get_tensor(name) for name in f.keys()}, f.metadata()


def _compare(new, old, exact=lambda name: False):
    """Asserts that the tensors `new` agree with the committed `old` as described above (float32
    tensors for which exact(name) holds: bit for bit); returns the worst float error seen, in
    units of its tensor's largest magnitude."""
    assert sorted(new) == sorted(old)
    worst = 0.0
    for name, value in old.items():
        got = new[name]
        assert got.dtype == value.dtype and got.shape == value.shape, name
        if value.dtype != np.float32 or exact(name):
            mismatches = int(np.count_nonzero(got.view(np.uint8) != value.view(np.uint8)))
            assert mismatches == 0, f"{name}: {mismatches} bytes of {value.nbytes} differ"
            continue
        if value.size == 0:
            continue
        diff = np.abs(got.astype(np.float64) - value.astype(np.float64))
        scale = float(np.abs(value).max())
        assert np.all(np.isfinite(diff)) and diff.max() <= FLOAT_TOL * scale, (
            f"{name}: max |new - old| {np.nanmax(diff):.3g} at entry {int(np.nanargmax(diff))}, "
            f"tolerance {FLOAT_TOL} x {scale:.3g}")
        if scale > 0:
            worst = max(worst, float(diff.max()) / scale)
    return worst


def _preprocessed(name):
    return name.endswith("preprocessed")   # numpy only: the same bits everywhere


def test_regeneration_is_bit_for_bit(tmp_path):
    """Bit for bit where the kernel path is the one that wrote the files, else within the
    tolerances above."""
    hashes = golden.generate(str(tmp_path))
    for name in ("golden_small_weights.safetensors", "golden_full_weights.safetensors"):
        assert hashes[name] == SHA["sha256"][name], name     # torch's RNG only: equal everywhere
    if hashes == SHA["sha256"]:
        return
    # The scans depend on numpy's RNG only (exact everywhere), but their metadata records the
    # environment.
    new, new_meta = _read(str(tmp_path / "golden_scans.safetensors"))
    old, old_meta = _read(os.path.join(DATA, "golden_scans.safetensors"))
    _compare(new, old, exact=lambda name: True)
    assert _stable_meta(new_meta) == _stable_meta(old_meta)
    for config in ("small", "full"):
        new, new_meta = _read(str(tmp_path / f"golden_{config}.safetensors"))
        old, old_meta = _read(os.path.join(DATA, f"golden_{config}.safetensors"))
        _compare(new, old, exact=_preprocessed)
        assert _stable_meta(new_meta) == _stable_meta(old_meta), config


def _beyond_tolerance(a):    # twice the tolerance on one entry
    a.flat[1] += np.float32(2 * FLOAT_TOL * np.abs(a).max())


def _change_index(a):        # one neighbour
    a.flat[3] += 1


def _last_bit(a):            # one ulp of one preprocessed coordinate
    a.flat[5] = np.nextafter(a.flat[5], np.float32(np.inf))


@pytest.mark.parametrize("name, change", [
    ("f1.cv.l2", _beyond_tolerance), ("f2.gru.l0", _beyond_tolerance),
    ("f2.pose.l0.t", _beyond_tolerance), ("f3.pose.l0.q", _beyond_tolerance),
    ("f2.T_world_cur", _beyond_tolerance),
    ("f1.pyramid.l1.group_idx", _change_index), ("f1.pyramid.l0.fps_idx", _change_index),
    ("f2.relay.idx", _change_index), ("f1.preprocessed", _last_bit)])
def test_tolerant_comparison_still_fails_on_a_regression(name, change):
    """The fallback of the test above is no blank cheque: twice the tolerance on one activation or
    pose entry, one changed index or one changed preprocessed bit fails it."""
    old, _ = _read(os.path.join(DATA, "golden_small.safetensors"))
    assert _compare({k: v.copy() for k, v in old.items()}, old, exact=_preprocessed) == 0.0
    new = {k: v.copy() for k, v in old.items()}
    change(new[name])
    with pytest.raises(AssertionError, match=name.replace(".", r"\.")):
        _compare(new, old, exact=_preprocessed)
