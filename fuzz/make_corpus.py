"""Writes the committed seed corpus of the fuzz targets (fuzz/README.md), deterministically.

    python3 fuzz/make_corpus.py      # rewrites fuzz/corpus/weights/* and fuzz/corpus/stream/*

Weights seeds are small (the complete valid file is 4 MB; scripts/fuzz.sh adds it from
tests/data): pieces of the small golden file and minimal files that reach each check of
weights_format.md. Stream seeds are programs in the input format of fuzz_stream.cpp.
"""
import json
import pathlib
import struct
import zlib

root = pathlib.Path(__file__).resolve().parent
golden = (root.parent / "tests/data/golden_small_weights.safetensors").read_bytes()


def container(meta, tensors, pad=True):
    """A safetensors file: tensors = [(name, shape, float list)], 64-byte aligned data."""
    data = b"".join(struct.pack("<%df" % len(v), *v) for _, _, v in tensors)
    meta = dict(meta)
    meta.setdefault("dslo_checksum", "%08x" % zlib.crc32(data))
    header = {"__metadata__": meta}
    offset = 0
    for name, shape, values in tensors:
        header[name] = {"dtype": "F32", "shape": shape,
                        "data_offsets": [offset, offset + 4 * len(values)]}
        offset += 4 * len(values)
    text = json.dumps(header, separators=(",", ":"))
    while pad and (8 + len(text)) % 64:
        text += " "
    return struct.pack("<Q", len(text)) + text.encode() + data


n = struct.unpack("<Q", golden[:8])[0]
header = json.loads(golden[8:8 + n])
meta = header["__metadata__"]
weights = {}
# Pieces of the golden file: the header alone, the header and the first tensors.
weights["golden_header_only"] = golden[:8 + n]
weights["golden_first_kib"] = golden[:8 + n + 1024]
# Minimal files: one tensor (fails the tensor set), a bad config, a NaN value, a misaligned one.
one = [("head.l0.rotation.bias", [4], [1.0, 0.0, 0.0, 0.0])]
weights["one_tensor"] = container(meta, one)
weights["nan_value"] = container(meta, [("head.l0.rotation.bias", [4], [float("nan"), 0, 0, 0])])
config = json.loads(meta["dslo_config"])
config["num_points"] = 1000000000
weights["huge_config"] = container(dict(meta, dslo_config=json.dumps(config)), one)
weights["misaligned"] = container(meta, one, pad=False)
weights["newer_version"] = container(dict(meta, dslo_format_version="2"), one)
weights["empty_header"] = struct.pack("<Q", 2) + b"{}"
weights["tiny"] = b"\x08\x00\x00\x00"

out = root / "corpus/weights"
out.mkdir(parents=True, exist_ok=True)
for name, blob in weights.items():
    (out / name).write_bytes(blob)


def f32(*values):
    return struct.pack("<%df" % len(values), *values)


def raw(points, step_code=0):
    return bytes([0 | step_code << 2]) + struct.pack("<H", len(points)) + b"".join(
        f32(*p) for p in points)


def synth(frame, stride=1, patches=(), step_code=0):
    blob = bytes([1 | step_code << 2, frame, stride - 1, len(patches)])
    for point, axis, value in patches:
        blob += struct.pack("<HB", point, axis) + f32(value)
    return blob


def good(frame, step_code=0):
    return bytes([3 | step_code << 2, frame])


stream = {
    "three_good_frames": b"\x00" + good(0) + good(1) + good(2),
    "sparse_in_the_middle": b"\x00" + good(0) + good(1) + raw([(5.0, 1.0, 0.0)] * 3 + [
        (3.0, -2.0, 0.5)]) + good(2) + good(3),
    "one_point_repeated": b"\x00" + good(4) + raw([(5.0, 1.0, 0.0)] * 600) + good(5),
    "huge_coordinates_lenient": b"\x10" + good(0) + synth(
        1, 2, [(0, 2, 1e37), (5, 1, -1e37), (9, 0, 3e38)]) + good(2),
    "nan_and_inf_points": b"\x00" + good(0) + synth(
        1, 1, [(1, 0, float("nan")), (2, 1, float("inf"))]) + good(2),
    "reset_and_switches": b"\x0f" + good(0) + good(1) + b"\x02" + good(2) + good(3),
    "equal_and_backward_time": b"\x00" + good(0) + good(1, 3) + good(2, 4) + good(3, 5),
    "nan_timestamp": b"\x00" + good(0) + good(1, 7) + good(2),
    "skipping_frames": b"\x00" + good(0) + good(3) + good(9, 6) + good(10),
    "tiny_raw_lenient": b"\x10" + raw([(1.0, 1.0, 1.0), (1e-30, 1e-30, 1e-30)]) + raw(
        [(0.0, 0.0, 0.0)] * 5),
}
out = root / "corpus/stream"
out.mkdir(parents=True, exist_ok=True)
for name, blob in stream.items():
    (out / name).write_bytes(blob)
print("wrote", len(weights), "weights and", len(stream), "stream seeds")
