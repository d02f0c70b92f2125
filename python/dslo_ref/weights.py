"""The DSLO weights file (weights_format.md): BatchNorm folding, canonical names, the writer and a
strict reader, and re-import into a folded DSLO model.

    python -m dslo_ref.weights --list            # canonical names and shapes in file order
    python -m dslo_ref.weights FILE              # check FILE and print its metadata
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import zlib
from typing import Dict, Tuple

import numpy as np
import torch

from .config import config_to_json, get_config, validate_config
from .layers import MLPLayer
from .model import DSLO

FORMAT_NAME = "dslo"
FORMAT_VERSION = 1
DATA_ALIGNMENT = 64
MAX_HEADER_BYTES = 100_000_000


class WeightsError(ValueError):
    """A weights file that breaks weights_format.md; the message names the file and the item."""


def canonical_name(module_path: str) -> str:
    """Module parameter path -> canonical tensor name: MLP layers drop their ".conv"."""
    return module_path.replace(".conv.", ".")


def fold_batchnorm(model: DSLO) -> Dict[str, torch.Tensor]:
    """Canonical tensors of `model` (folded or not) with every BatchNorm folded (decision 11):
    W' = W * (gamma / sqrt(var + eps))[:, None], b' = beta - mean * gamma / sqrt(var + eps).
    The fold is computed in float64 and rounded once to float32."""
    out: Dict[str, torch.Tensor] = {}
    folded_prefixes = set()
    for path, module in model.named_modules():
        if isinstance(module, MLPLayer) and module.bn is not None:
            bn = module.bn
            scale = bn.weight.detach().double() / torch.sqrt(bn.running_var.double() + bn.eps)
            W = module.conv.weight.detach().double() * scale[:, None]
            b = bn.bias.detach().double() - bn.running_mean.double() * scale
            out[f"{path}.weight"] = W.float().contiguous()
            out[f"{path}.bias"] = b.float().contiguous()
            folded_prefixes.add(path + ".")
    for path, p in model.named_parameters():
        if any(path.startswith(pre) for pre in folded_prefixes):
            continue   # conv weights and BN affine parameters of folded layers are done above
        out[canonical_name(path)] = p.detach().float().contiguous()
    return dict(sorted(out.items()))


def expected_shapes() -> Dict[str, Tuple[int, ...]]:
    """The canonical tensor set of format version 1, name -> shape, in file order."""
    model = DSLO(get_config("small"), folded=True)
    return {canonical_name(n): tuple(p.shape) for n, p in
            sorted(((canonical_name(n), p) for n, p in model.named_parameters()))}


def crc32_hex(data: bytes) -> str:
    return f"{zlib.crc32(data) & 0xFFFFFFFF:08x}"


_ST_DTYPES = {np.dtype("<f4"): "F32", np.dtype("<i4"): "I32"}


def safetensors_bytes(arrays: Dict[str, np.ndarray], metadata: Dict[str, str]) -> bytes:
    """A safetensors file with weights_format.md's layout rules: tensors in byte-wise name order
    from data offset 0, "__metadata__" first in a compact ASCII header, padded with spaces so the
    data start at a multiple of 64. arrays: float32 or int32 numpy arrays (little-endian)."""
    names = sorted(arrays, key=lambda s: s.encode("utf-8"))
    blobs, entries, offset = [], {}, 0
    for name in names:
        a = np.ascontiguousarray(arrays[name])
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        if a.dtype not in _ST_DTYPES:
            raise WeightsError(f"tensor {name}: dtype {a.dtype} is neither float32 nor int32")
        raw = a.tobytes()
        entries[name] = {"dtype": _ST_DTYPES[a.dtype], "shape": list(a.shape),
                         "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    data = b"".join(blobs)
    meta = dict(metadata)
    meta.setdefault("dslo_checksum", crc32_hex(data))
    header = {"__metadata__": meta}
    header.update(entries)
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=True).encode("ascii")
    text += b" " * ((-(8 + len(text))) % DATA_ALIGNMENT)
    return struct.pack("<Q", len(text)) + text + data


def serialize(tensors: Dict[str, torch.Tensor], cfg: dict, description: str) -> bytes:
    """The bytes of a weights file (weights_format.md)."""
    validate_config(cfg)
    arrays = {}
    for name, t in tensors.items():
        if t.dtype != torch.float32:
            raise WeightsError(f"tensor {name}: dtype {t.dtype}, format version 1 stores float32")
        arrays[name] = t.detach().cpu().contiguous().numpy()
    return safetensors_bytes(arrays, {
        "format": FORMAT_NAME,
        "dslo_format_version": str(FORMAT_VERSION),
        "dslo_config": config_to_json(cfg),
        "dslo_description": description,
    })


def write_weights(path: str, tensors: Dict[str, torch.Tensor], cfg: dict, description: str) -> None:
    check_tensor_set(tensors, path)
    with open(path, "wb") as f:
        f.write(serialize(tensors, cfg, description))


def check_tensor_set(tensors: Dict[str, Tuple], where: str) -> None:
    expected = expected_shapes()
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    if missing:
        raise WeightsError(f"{where}: missing tensor {missing[0]} ({len(missing)} missing)")
    if extra:
        raise WeightsError(f"{where}: unknown tensor {extra[0]} ({len(extra)} unknown)")
    for name, shape in expected.items():
        got = tuple(tensors[name].shape) if hasattr(tensors[name], "shape") else tuple(tensors[name])
        if got != shape:
            raise WeightsError(f"{where}: tensor {name} has shape {list(got)}, expected {list(shape)}")


def _no_duplicates(pairs):
    keys = [k for k, _ in pairs]
    if len(keys) != len(set(keys)):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise WeightsError(f"duplicate key {dup!r} in the header")
    return dict(pairs)


def read_weights(path: str):
    """Reads and checks a weights file in the order of weights_format.md "What a reader checks".
    Returns (tensors: name -> float32 torch tensor, cfg: dict, metadata: dict)."""
    with open(path, "rb") as f:
        blob = f.read()
    if len(blob) < 8:
        raise WeightsError(f"{path}: file shorter than 8 bytes")
    (n,) = struct.unpack("<Q", blob[:8])
    if n > len(blob) - 8 or n > MAX_HEADER_BYTES:
        raise WeightsError(f"{path}: header length {n} exceeds the file or the limit")
    if (8 + n) % DATA_ALIGNMENT:
        raise WeightsError(f"{path}: data section starts at {8 + n}, not a multiple of 64")
    try:
        header = json.loads(blob[8:8 + n].decode("utf-8"), object_pairs_hook=_no_duplicates)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WeightsError(f"{path}: header is not valid JSON: {e}") from None
    if not isinstance(header, dict) or not isinstance(header.get("__metadata__"), dict):
        raise WeightsError(f"{path}: header has no __metadata__ object")
    meta = header.pop("__metadata__")
    if not all(isinstance(v, str) for v in meta.values()):
        raise WeightsError(f"{path}: a __metadata__ value is not a string")
    if meta.get("format") != FORMAT_NAME:
        raise WeightsError(f"{path}: metadata format is {meta.get('format')!r}, expected 'dslo'")
    version_text = meta.get("dslo_format_version", "")
    if not version_text.isdigit():
        raise WeightsError(f"{path}: dslo_format_version {version_text!r} is not an integer")
    version = int(version_text)
    if version > FORMAT_VERSION:
        raise WeightsError(f"{path}: format version {version} is newer than this reader's "
                           f"{FORMAT_VERSION}")
    if version < 1:
        raise WeightsError(f"{path}: invalid format version {version}")
    data = blob[8 + n:]
    checksum = meta.get("dslo_checksum", "")
    if len(checksum) != 8 or any(c not in "0123456789abcdef" for c in checksum):
        raise WeightsError(f"{path}: dslo_checksum {checksum!r} is not 8 lowercase hex digits")
    if crc32_hex(data) != checksum:
        raise WeightsError(f"{path}: checksum mismatch (file says {checksum}, data is "
                           f"{crc32_hex(data)})")
    ranges = []
    for name, e in header.items():
        if not isinstance(e, dict) or e.get("dtype") != "F32":
            raise WeightsError(f"{path}: tensor {name}: dtype must be F32")
        shape, offs = e.get("shape"), e.get("data_offsets")
        if not (isinstance(shape, list) and all(isinstance(d, int) and d >= 0 for d in shape)):
            raise WeightsError(f"{path}: tensor {name}: bad shape {shape}")
        if not (isinstance(offs, list) and len(offs) == 2 and all(isinstance(o, int) for o in offs)
                and 0 <= offs[0] <= offs[1]):
            raise WeightsError(f"{path}: tensor {name}: bad data_offsets {offs}")
        if offs[1] - offs[0] != 4 * int(np.prod(shape, dtype=np.int64)):
            raise WeightsError(f"{path}: tensor {name}: {offs[1] - offs[0]} bytes for shape {shape}")
        ranges.append((offs[0], offs[1], name))
    pos = 0
    for begin, end, name in sorted(ranges):
        if begin != pos:
            raise WeightsError(f"{path}: tensor {name}: starts at {begin}, expected {pos} "
                               "(hole or overlap)")
        pos = end
    if pos != len(data):
        raise WeightsError(f"{path}: tensors end at {pos}, the data section has {len(data)} bytes")
    tensors = {}
    for name, e in header.items():
        b, en = e["data_offsets"]
        arr = np.frombuffer(data, dtype="<f4", count=(en - b) // 4, offset=b).astype(np.float32)
        tensors[name] = torch.from_numpy(arr.reshape(e["shape"]).copy())
    check_tensor_set(tensors, path)
    try:
        cfg = json.loads(meta.get("dslo_config", ""))
        validate_config(cfg)
    except (json.JSONDecodeError, ValueError, KeyError, TypeError) as e:
        raise WeightsError(f"{path}: invalid dslo_config: {e}") from None
    return tensors, cfg, meta


def load_folded_model(path: str) -> DSLO:
    """Re-import: a folded DSLO (conv with bias, no BatchNorm) holding the file's tensors."""
    tensors, cfg, _ = read_weights(path)
    model = DSLO(cfg, folded=True)
    state = {n: tensors[canonical_name(n)] for n, _ in model.named_parameters()}
    model.load_state_dict(state, strict=True)
    return model.eval()


def folded_copy(model: DSLO) -> DSLO:
    """The folded form of an (unfolded) model, for comparing outputs."""
    folded = DSLO(model.cfg, folded=True)
    tensors = fold_batchnorm(model)
    folded.load_state_dict({n: tensors[canonical_name(n)] for n, _ in folded.named_parameters()},
                           strict=True)
    return folded.eval()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_ref.weights", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", nargs="?")
    ap.add_argument("--list", action="store_true", help="print the canonical tensor list")
    args = ap.parse_args(argv)
    if args.list:
        total = 0
        for name, shape in expected_shapes().items():
            print(f"{name} {list(shape)}")
            total += int(np.prod(shape))
        print(f"# {len(expected_shapes())} tensors, {total} float32 values")
        return 0
    if not args.file:
        ap.error("give a FILE or --list")
    tensors, cfg, meta = read_weights(args.file)
    print(json.dumps({k: v for k, v in meta.items()}, indent=1))
    print(f"{len(tensors)} tensors, {sum(t.numel() for t in tensors.values())} values: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
