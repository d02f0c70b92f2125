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


def test_regeneration_is_bit_for_bit(tmp_path):
    hashes = golden.generate(str(tmp_path))
    same_environment = golden.environment() == SHA["environment"]
    for name in ("golden_scans.safetensors", "golden_small_weights.safetensors",
                 "golden_full_weights.safetensors"):
        assert hashes[name] == SHA["sha256"][name], name     # RNG-only: equal everywhere
    if same_environment:
        assert hashes == SHA["sha256"]
        return
    # Another torch / numpy / CPU kernel path: the outputs may differ in their last bits.
    for config in ("small", "full"):
        new = load_file(str(tmp_path / f"golden_{config}.safetensors"))
        old = load_file(os.path.join(DATA, f"golden_{config}.safetensors"))
        assert set(new) == set(old)
        for name, value in old.items():
            if name.endswith(("fps_idx", "group_idx", "preprocessed")):
                assert np.array_equal(new[name], value), name
            elif value.dtype == np.float32:
                np.testing.assert_allclose(new[name], value, atol=1e-4, rtol=1e-3, err_msg=name)
