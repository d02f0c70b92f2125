"""The weights file: fold, export, re-import, the strict reader, and third-party readability."""
import json
import os
import struct
import zlib

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

from dslo_ref import export, weights
from dslo_ref.config import get_config
from dslo_ref.model import DSLO


@pytest.fixture(scope="module")
def unfolded():
    return export.random_model(11, "small")


@pytest.fixture(scope="module")
def weights_file(tmp_path_factory, unfolded):
    path = str(tmp_path_factory.mktemp("w") / "w.safetensors")
    weights.write_weights(path, weights.fold_batchnorm(unfolded), unfolded.cfg, "test file")
    return path


def test_batchnorm_stats_are_non_trivial(unfolded):
    bn = unfolded.cv.l2.embed[0].bn
    assert bn.running_mean.abs().max() > 0.05 and (bn.running_var - 1).abs().max() > 0.1
    assert (bn.weight - 1).abs().max() > 0.05 and bn.bias.abs().max() > 0.05


def test_fold_formula(unfolded):
    layer = unfolded.pyramid.l1.mlp[2]
    bn = layer.bn
    scale = bn.weight / torch.sqrt(bn.running_var + 1e-5)
    t = weights.fold_batchnorm(unfolded)
    torch.testing.assert_close(t["pyramid.l1.mlp.2.weight"], layer.conv.weight * scale[:, None])
    torch.testing.assert_close(t["pyramid.l1.mlp.2.bias"], bn.bias - bn.running_mean * scale)


def test_folding_does_not_change_outputs(unfolded):
    folded = weights.folded_copy(unfolded)
    g = torch.Generator().manual_seed(3)
    a = torch.rand(2, 1024, 3, generator=g) * 30 - 15
    b = a + 0.03 * torch.randn(2, 1024, 3, generator=g)
    with torch.no_grad():
        pa_u, pb_u = unfolded.build_pyramid(a), unfolded.build_pyramid(b)
        pa_f, pb_f = folded.build_pyramid(a), folded.build_pyramid(b)
        for l in range(4):
            assert (pa_u.features[l] - pa_f.features[l]).abs().max() < 1e-5
        first_u = unfolded.forward_pair(pb_u, pa_u)
        first_f = folded.forward_pair(pb_f, pa_f)
        second_u = unfolded.forward_pair(pa_u, pb_u, first_u.pose, first_u.state)
        second_f = folded.forward_pair(pa_f, pb_f, first_f.pose, first_f.state)
    for u, f in ((first_u, first_f), (second_u, second_f)):
        for name in u.poses:
            assert (u.poses[name][0] - f.poses[name][0]).abs().max() < 1e-5
            assert (u.poses[name][1] - f.poses[name][1]).abs().max() < 1e-5


def test_export_reimport_identical(unfolded, weights_file):
    tensors, cfg, meta = weights.read_weights(weights_file)
    expected = weights.fold_batchnorm(unfolded)
    assert set(tensors) == set(expected) == set(weights.expected_shapes())
    for name, t in expected.items():
        assert torch.equal(tensors[name], t), name
    assert cfg == unfolded.cfg
    model = weights.load_folded_model(weights_file)
    for name, p in model.named_parameters():
        assert torch.equal(p, expected[weights.canonical_name(name)])
    assert meta["dslo_description"] == "test file"


def test_layout_metadata_and_checksum(weights_file):
    blob = open(weights_file, "rb").read()
    (n,) = struct.unpack("<Q", blob[:8])
    assert (8 + n) % 64 == 0
    header = json.loads(blob[8:8 + n])
    assert next(iter(header)) == "__metadata__"
    meta = header.pop("__metadata__")
    assert meta["format"] == "dslo" and meta["dslo_format_version"] == "1"
    assert meta["dslo_checksum"] == f"{zlib.crc32(blob[8 + n:]):08x}"
    assert json.loads(meta["dslo_config"]) == get_config("small")
    names = list(header)
    assert names == sorted(names, key=str.encode)
    assert header[names[0]]["data_offsets"][0] == 0
    assert header[names[-1]]["data_offsets"][1] == len(blob) - 8 - n
    assert zlib.crc32(b"123456789") == 0xCBF43926


def test_safetensors_package_reads_our_files(weights_file):
    ours, _, _ = weights.read_weights(weights_file)
    theirs = load_file(weights_file)
    assert set(theirs) == set(ours)
    assert all(torch.equal(theirs[k], ours[k]) for k in ours)
    with safe_open(weights_file, "pt") as f:
        assert f.metadata()["format"] == "dslo"


def test_checkpoint_export_matches_fold(tmp_path, unfolded):
    ckpt = tmp_path / "c.pt"
    export.save_checkpoint(str(ckpt), unfolded, "trained on nothing")
    out = tmp_path / "c.safetensors"
    export.main([str(ckpt), str(out)])
    tensors, _, meta = weights.read_weights(str(out))
    assert meta["dslo_description"] == "trained on nothing"
    for name, t in weights.fold_batchnorm(unfolded).items():
        assert torch.equal(tensors[name], t)


def test_random_export_is_deterministic(tmp_path):
    a, b, c = (str(tmp_path / f"{x}.safetensors") for x in "abc")
    export.main(["--random", "--seed", "4", "--config", "small", a])
    export.main(["--random", "--seed", "4", "--config", "small", b])
    export.main(["--random", "--seed", "5", "--config", "small", c])
    assert open(a, "rb").read() == open(b, "rb").read() != open(c, "rb").read()


def _rewrite(path, out, edit_header=None, edit_data=None, fix_crc=True):
    blob = open(path, "rb").read()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8:8 + n])
    data = bytearray(blob[8 + n:])
    if edit_data:
        edit_data(data)
    if edit_header:
        edit_header(header)
    if fix_crc:
        header["__metadata__"]["dslo_checksum"] = f"{zlib.crc32(bytes(data)):08x}"
    text = json.dumps(header).encode()
    text += b" " * ((-(8 + len(text))) % 64)
    open(out, "wb").write(struct.pack("<Q", len(text)) + text + bytes(data))
    return out


@pytest.mark.parametrize("case, message", [
    ("checksum", "checksum mismatch"),
    ("newer", "format version 2 is newer than this reader's 1"),
    ("format", "format"),
    ("missing", "missing tensor"),
    ("shape", "has shape"),
    ("dtype", "dtype must be F32"),
    ("hole", "hole or overlap"),
    ("config", "invalid dslo_config"),
])
def test_reader_rejects(tmp_path, weights_file, case, message):
    out = str(tmp_path / "bad.safetensors")
    first = "cv.coarse.embed.0.bias"

    def set_meta(key, value):
        return lambda h: h["__metadata__"].__setitem__(key, value)

    edits = {
        "checksum": dict(edit_data=lambda d: d.__setitem__(0, d[0] ^ 1), fix_crc=False),
        "newer": dict(edit_header=set_meta("dslo_format_version", "2")),
        "format": dict(edit_header=set_meta("format", "gguf")),
        "missing": dict(edit_header=lambda h: h.__setitem__("head.l0.rotation.bias_",
                                                              h.pop("head.l0.rotation.bias"))),
        "shape": dict(edit_header=lambda h: h[first].__setitem__("shape", [2, 64])),
        "dtype": dict(edit_header=lambda h: h[first].__setitem__("dtype", "F16")),
        "hole": dict(edit_header=lambda h: h[first].__setitem__(
            "data_offsets", [h[first]["data_offsets"][0] + 4, h[first]["data_offsets"][1] + 4])),
        "config": dict(edit_header=set_meta("dslo_config", json.dumps({"num_points": 5}))),
    }
    _rewrite(weights_file, out, **edits[case])
    with pytest.raises(weights.WeightsError, match=message):
        weights.read_weights(out)


def test_reader_rejects_misaligned_data(tmp_path, weights_file):
    blob = open(weights_file, "rb").read()
    (n,) = struct.unpack("<Q", blob[:8])
    bad = struct.pack("<Q", n + 1) + blob[8:8 + n] + b" " + blob[8 + n:]
    path = tmp_path / "misaligned.safetensors"
    path.write_bytes(bad)
    with pytest.raises(weights.WeightsError, match="multiple of 64"):
        weights.read_weights(str(path))


def test_expected_shapes_match_unfolded_model():
    model = DSLO(get_config("small"))
    convs = {n[:-len(".conv.weight")]: tuple(p.shape) for n, p in model.named_parameters()
             if n.endswith(".conv.weight")}
    shapes = weights.expected_shapes()
    for layer, shape in convs.items():
        assert shapes[layer + ".weight"] == shape and shapes[layer + ".bias"] == shape[:1]
    assert len(shapes) == 240


def test_format_doc_lists_every_tensor():
    """weights_format.md's generated list is the reader's canonical set, in file order."""
    from conftest import ROOT
    text = open(os.path.join(ROOT, "weights_format.md")).read()
    listing = text.split("## Generated tensor list (file order)")[1].split("```")[1]
    names = [line.split(" ")[0] for line in listing.strip().splitlines()]
    shapes = [json.loads(line.split(" ", 1)[1]) for line in listing.strip().splitlines()]
    assert names == list(weights.expected_shapes())
    assert [tuple(s) for s in shapes] == list(weights.expected_shapes().values())


def test_command_lines(tmp_path):
    """The documented commands run as modules and report their result."""
    import subprocess
    import sys
    out = tmp_path / "r.safetensors"
    env = dict(os.environ, PYTHONPATH=os.path.join(os.path.dirname(__file__), "..", "..", "python"))
    run = lambda *a: subprocess.run([sys.executable, "-m", *a], capture_output=True, text=True,
                                    env=env, check=False)
    r = run("dslo_ref.export", "--random", "--seed", "9", "--config", "small", str(out))
    assert r.returncode == 0, r.stderr
    r = run("dslo_ref.weights", str(out))
    assert r.returncode == 0 and "240 tensors, 1062979 values: ok" in r.stdout
    assert '"untrained: dslo_ref.export --random --seed 9 --config small"' in r.stdout
    with pytest.raises(SystemExit):
        export.main(["--random", str(out), str(out)])   # --random takes exactly one path
