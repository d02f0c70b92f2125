"""The DSLO trainer (docs/network.md "Training loss").

    python -m dslo_train --cache data/cache --train-seqs 00,01 --val-seqs 07 --out data/run1 \
        [--config full|small|sim2048] [--time-budget 3600] [--resume] [--chain K]
    torchrun --nproc_per_node=G -m dslo_train ...          (DistributedDataParallel, one GPU each)

A sample is three consecutive frames (t, t+1, t+2): the pair (t+1 in t) runs as a first pair
(coarse estimate, zero state), the pair (t+2 in t+1) with sequential initialisation from it and
its relayed LSTM state, and the pair (t+2 in t) as a first pair; the three losses add.
--chain K makes a sample K+1 frames: K consecutive pairs in a stream, the state relayed K-1
times, then the skip pair (t+2 in t) (layer_graph.md A10; K = 2 is docs/network.md's three-frame sample). Adam
(0.9, 0.999), lr 1e-3 decayed x0.7 every 26 epochs down to 1e-5, batch 8 (docs/network.md "Training loss";
all four are options). Checkpoints are dslo_ref.export's format, so the exporter reads them.
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader
from torch.utils.data.distributed import DistributedSampler

from dslo_ref.config import get_config, validate_config
from dslo_ref.loss import PoseLoss
from dslo_ref.model import DSLO

from .chain_loss import chain_rotation_loss
from .data import Augmentation, CachedSequence, ChainDataset, KittiSequence, LiveSequence, chain_pairs
from .ema import WeightEMA


def speed_up(model: DSLO, device, selection: str = "auto", layers: str = "fast",
             products: str = "torch") -> dict:
    """The trainer's faster paths, each the same function as the reference (issue 14):
    selection "native": the library's FPS / kNN / ball query kernels (`import dslo`, the same
    indices), "torch": dslo_ref's own, "auto": native when the bindings import and the device is
    the CPU; layers "fast": dslo_train.fast (split first layers, and BatchNorm + ReLU fused in
    the library's kernels when the bindings import), "reference": dslo_ref's; products
    "library": the fast layers' MLP products through the library's dense kernel
    (dslo_train.fast.use_library_products; needs the bindings, the fast layers and the CPU),
    "torch": torch's, "auto": the library's where the bindings import, the layers are fast, the
    device is the CPU and dslo_train.fast.library_products_faster times them faster than torch's
    on this machine (the same function either way, summed in another order). -> what was chosen,
    for the log (with products "auto", also the probe's seconds a round)."""
    from dslo_ref import selection as sel
    from .fast import accelerate, library_products_faster, use_fused_batchnorm, use_library_products
    if selection not in ("auto", "native", "torch"):
        raise ValueError(f"--selection must be auto, native or torch, got {selection!r}")
    if layers not in ("fast", "reference"):
        raise ValueError(f"--layers must be fast or reference, got {layers!r}")
    if products not in ("torch", "library", "auto"):
        raise ValueError(f"--products must be torch, library or auto, got {products!r}")
    if products == "library" and (layers != "fast" or torch.device(device).type != "cpu"):
        raise ValueError("--products library needs --layers fast on the CPU")
    native = selection == "native" or (selection == "auto" and torch.device(device).type == "cpu")
    if native:
        try:
            sel.use_native_selection(True)
        except ImportError:
            if selection == "native":
                raise ImportError("--selection native needs the bindings: bash scripts/install_bindings.sh")
            native = False
    if not native:
        sel.use_native_selection(False)
    accelerate(model, layers == "fast")
    fused = False
    if layers == "fast" and torch.device(device).type == "cpu":
        try:
            use_fused_batchnorm(True)
            fused = True
        except ImportError:
            pass
    if not fused:
        use_fused_batchnorm(False)
    probe = None
    if products == "auto":
        products = "torch"
        if layers == "fast" and torch.device(device).type == "cpu":
            try:
                faster, probe = library_products_faster()
                if is_distributed():   # every process the same products: rank 0's probe decides
                    flag = torch.tensor([int(faster)])
                    dist.broadcast(flag, 0)
                    faster = bool(flag.item())
                products = "library" if faster else "torch"
            except ImportError:
                pass
    if products == "library":
        try:
            use_library_products(True)
        except ImportError:
            raise ImportError("--products library needs the bindings: bash scripts/install_bindings.sh")
    else:
        use_library_products(False)
    chosen = {"selection": "native" if native else "torch", "layers": layers,
              "batchnorm": "fused" if fused else "torch", "products": products}
    if probe is not None:
        chosen["products_probe_s"] = {k: round(v, 4) for k, v in probe.items()}
    return chosen


def named_config(name: str) -> dict:
    """ "full" and "small" are dslo_ref's; "sim2048" is the reduced config the CPU-trained
    default model uses: 2048 input points, levels 512/256/64/32, every other value the default."""
    if name in ("full", "small"):
        return get_config(name)
    if name == "sim2048":
        cfg = get_config("full")
        cfg["num_points"] = 2048
        for lv, n in zip(cfg["levels"], (512, 256, 64, 32)):
            lv["points"] = n
        validate_config(cfg)
        return cfg
    if name.endswith(".json"):
        cfg = json.loads(Path(name).read_text())
        validate_config(cfg)
        return cfg
    raise ValueError(f"unknown config {name!r} (full, small, sim2048 or a .json file)")


def build_optimizer(model: nn.Module, loss_fn: nn.Module, lr: float) -> torch.optim.Optimizer:
    """Adam over the model's parameters and the loss's (its learned weighting, PoseLoss)."""
    return torch.optim.Adam(list(model.parameters()) + list(loss_fn.parameters()), lr=lr, betas=(0.9, 0.999))


def train_step(net: "ChainForward", opt: torch.optim.Optimizer, batch: dict, device,
               optimizer_scope=contextlib.nullcontext):
    """One optimizer step on a batch: the chain's forward, backward, Adam. optimizer_scope() wraps
    the optimizer's calls (the throughput benchmark, dslo_train.bench, labels them there).
    -> (loss, pair losses, samples in the batch)"""
    pts, q_gt, t_gt = (batch[k].to(device) for k in ("points", "q_gt", "t_gt"))
    loss, pair_losses, _ = net(pts, q_gt, t_gt)
    with optimizer_scope():
        opt.zero_grad(set_to_none=True)
    loss.backward()
    with optimizer_scope():
        opt.step()
    return loss, pair_losses, len(pts)


class ChainForward(nn.Module):
    """The whole training graph of one batch in one forward(), so DistributedDataParallel sees
    every parameter use (the network and the loss's s_t, s_q) inside its own forward call.

    A sample's consecutive pairs run as a stream does: the first as a first pair (coarse
    estimate, zero state), each later one with sequential initialisation from the previous
    pair's output and its relayed LSTM state; then the skip pair (0, 2) as a first pair.
    chain = 2 is docs/network.md's three-frame sample. bptt > 0 cuts the gradient through the
    relayed state after that many relays (truncated backpropagation through time). temporal
    False: nothing is relayed (every pair's state zero, the engine's default stream,
    OdometryOptions::temporal); the later pairs still start from the previous pair's output."""

    def __init__(self, model: DSLO, loss: PoseLoss, chain: int = 2, bptt: int = 0,
                 temporal: bool = True, chain_rotation_weight: float = 0.0):
        super().__init__()
        self.model = model
        self.loss = loss
        chain_pairs(chain)   # rejects a chain < 2 with a clear error
        self.chain = chain
        self.bptt = bptt
        self.temporal = temporal
        # dslo_train.chain_loss: 0 is the reference's loss alone.
        self.chain_rotation_weight = chain_rotation_weight

    def unused_parameters(self) -> list:
        """The model's parameters this chain's loss never reaches: the relay's (relay.*) when
        nothing is relayed (temporal False). The trainer freezes them, so that they keep the
        values they started with and DistributedDataParallel, which requires every trainable
        parameter to get a gradient each step, does not stop at the second one."""
        return [] if self.temporal else list(self.model.relay.parameters())

    def forward(self, points: torch.Tensor, q_gt: torch.Tensor, t_gt: torch.Tensor):
        """points (B, chain+1, N, 3); q_gt (B, P, 4), t_gt (B, P, 3) in chain_pairs order.
        -> (total loss, per-pair losses (P,), level-0 poses of the P pairs)."""
        pyr = [self.model.build_pyramid(points[:, j]) for j in range(self.chain + 1)]
        outs = [self.model.forward_pair(pyr[1], pyr[0])]
        for j in range(1, self.chain):
            prev = outs[-1]
            # Sequential initialisation starts from the previous pair's output as a given input
            # (as at inference); the relayed state stays in the graph so the relay learns.
            init = tuple(x.detach() for x in prev.pose)
            state = prev.state if self.temporal else None
            if state is not None and self.bptt and j % self.bptt == 0:
                state = tuple(x.detach() for x in state)
            outs.append(self.model.forward_pair(pyr[j + 1], pyr[j], init=init, state=state))
        outs.append(self.model.forward_pair(pyr[2], pyr[0]))
        losses = torch.stack([self.loss(out.poses, q_gt[:, j], t_gt[:, j]) for j, out in enumerate(outs)])
        total = losses.sum()
        if self.chain_rotation_weight:
            stream = [out.pose[0] for out in outs[:self.chain]]   # the stream pairs, not the skip pair
            total = total + self.chain_rotation_weight * torch.exp(-self.loss.s_q.detach()) \
                * chain_rotation_loss(stream, q_gt)
        return total, losses.detach(), [out.pose for out in outs]


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return 0.0


def malloc_in_use() -> str:
    """The process's heap allocator: "tcmalloc" or "jemalloc" when one is loaded (LD_PRELOAD, as
    scripts/train_default_model.sh does), else "glibc". It matters for the trainer's speed: glibc
    returns every freed block above 32 MiB (its mmap threshold's limit) to the kernel, so each
    step's large activations are fresh pages again, faulted and zeroed on first touch
    (python/README.md, "Trainer throughput")."""
    try:
        with open("/proc/self/maps") as f:
            maps = f.read()
    except OSError:
        return "unknown"
    for name in ("tcmalloc", "jemalloc"):
        if f"lib{name}" in maps:
            return name
    return "glibc"


def lr_at_epoch(epoch: int, base: float, decay: float, every: int, floor: float) -> float:
    """docs/network.md: lr 1e-3 decayed x0.7 every 26 epochs, to 1e-5 (a floor, not a stop)."""
    return max(base * decay ** (epoch // every), floor)


def warmup_factor(step: int, warmup_steps: int) -> float:
    """The learning rate's factor at optimizer step `step` (0 = the run's first): a linear ramp
    (step + 1) / warmup_steps over the first warmup_steps steps, then 1. A run that starts with a
    fresh Adam state (every run from --init-weights) then moves its weights slowly while Adam's
    second moments are estimated from a few steps only."""
    return 1.0 if warmup_steps <= 0 or step >= warmup_steps else (step + 1) / warmup_steps


def resume_batch(state: dict, batch_size: int, world: int, log) -> int:
    """Where this process starts in the current epoch's batches.

    The epoch's order is one seeded permutation; DistributedSampler deals it out round-robin, so
    after k samples (a multiple of batch_size * world) exactly the first k of the permutation
    are done whatever the world size. Resuming by samples keeps that true when a run continues
    with another number of processes; a batch count would not (checkpoints written before
    samples_in_epoch existed only have it, and are resumed by it)."""
    if "samples_in_epoch" not in state:
        return state["batch_in_epoch"]
    done, per_step = state["samples_in_epoch"], batch_size * world
    if done % per_step:
        log({"event": "warning", "message": f"{done} samples of this epoch done is not a multiple of "
             f"batch {batch_size} x {world} processes: resuming at {done // per_step * per_step}"})
    return done // per_step


def pose_errors(pose, q_gt: torch.Tensor, t_gt: torch.Tensor):
    """Translation error [m] and rotation error [deg] of predicted (q, t) vs ground truth, (B,)."""
    q, t = pose
    t_err = (t - t_gt).norm(dim=-1)
    dot = (q * q_gt).sum(-1).abs().clamp(max=1.0)
    r_err = torch.rad2deg(2.0 * torch.acos(dot))
    return t_err, r_err


def rotation_error_vector(q: torch.Tensor, q_gt: torch.Tensor) -> torch.Tensor:
    """Axis-angle [deg] of R_gt^-1 R, (B, 3) in the camera axes (x pitch, y yaw, z roll), from
    unit quaternions (w, x, y, z). Its mean over many pairs is the estimator's bias, which is what
    accumulates into drift (a mean error of 0.01 deg a pair is ~1.5 deg per 100 m at KITTI's speed),
    while the mean of r_err is dominated by the noise."""
    aw, av, bw, bv = q_gt[..., :1], q_gt[..., 1:], q[..., :1], q[..., 1:]
    w = aw * bw + (av * bv).sum(-1, keepdim=True)
    v = aw * bv - bw * av - torch.cross(av, bv, dim=-1)
    v = torch.where(w < 0, -v, v)  # q and -q are the same rotation
    norm = v.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(norm, w.abs())
    return torch.rad2deg(torch.where(norm > 0, v * (angle / norm.clamp(min=1e-30)), 2.0 * v))


# ---- distributed set-up --------------------------------------------------------------------------
def setup_distributed(backend: str | None):
    """-> (rank, world size, device). torchrun sets WORLD_SIZE/RANK/LOCAL_RANK; gloo on the CPU,
    nccl with CUDA unless --backend says otherwise."""
    if "WORLD_SIZE" not in os.environ:
        return 0, 1, torch.device("cuda" if torch.cuda.is_available() else "cpu")
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    use_cuda = torch.cuda.is_available() and backend != "gloo"
    if use_cuda:
        torch.cuda.set_device(local_rank)
    dist.init_process_group(backend or ("nccl" if use_cuda else "gloo"))
    device = torch.device("cuda", local_rank) if use_cuda else torch.device("cpu")
    return dist.get_rank(), dist.get_world_size(), device


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized()


# ---- checkpoints -----------------------------------------------------------------------------------
def _save_atomic(ckpt: dict, path: Path) -> None:
    """Write then rename: a checkpoint on disk is always complete."""
    tmp = path.with_suffix(".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(path)


def save_checkpoint(path: Path, model: DSLO, loss: PoseLoss, opt, state: dict, description: str,
                    ema: WeightEMA | None = None) -> None:
    """Keys "model", "config", "description" are what dslo_ref.export reads; the rest is for
    --resume (with --ema, "ema": the weight average)."""
    ckpt = {"model": model.state_dict(), "config": model.cfg, "description": description,
            "loss": loss.state_dict(), "optimizer": opt.state_dict(), "trainer": state}
    if ema is not None:
        ckpt["ema"] = ema.state_dict()
    _save_atomic(ckpt, path)


def save_average(path: Path, model: DSLO, loss: PoseLoss, ema: WeightEMA, description: str) -> None:
    """The weight average as an export-ready checkpoint (what dslo_train.average writes)."""
    _save_atomic({"model": ema.shadow, "config": model.cfg, "loss": loss.state_dict(),
                  "description": description + ema.describe()}, path)


def load_sequences(args, names: list, cfg: dict, log) -> list:
    if args.kitti_root:   # KITTI layout, preprocessed on the fly (e.g. the real data set)
        return [LiveSequence(KittiSequence(Path(args.kitti_root) / "sequences" / n), cfg) for n in names]
    seqs = []
    for n in names:
        stem = Path(args.cache) / n
        if args.skip_missing and not stem.with_name(n + ".npy").exists():
            log({"event": "warning", "message": f"cache {stem}.npy missing: sequence {n} left out"})
            continue
        seqs.append(CachedSequence(stem))
    return seqs


@torch.no_grad()
def validate(net: ChainForward, loader, device, max_batches: int):
    """Mean level-0 translation [m] / rotation [deg] error of the consecutive pairs (not the skip
    pair), their mean error vectors (the bias: rotation_error_vector, t - t_gt), and the mean loss,
    over the first max_batches of the validation loader (eval mode)."""
    net.eval()
    t_errs, r_errs, losses, r_vecs, t_vecs = [], [], [], [], []
    for b, batch in enumerate(loader):
        if b >= max_batches:
            break
        pts, q_gt, t_gt = (batch[k].to(device) for k in ("points", "q_gt", "t_gt"))
        loss, _, poses = net(pts, q_gt, t_gt)
        losses.append(loss.item())
        for j in range(net.chain):
            te, re = pose_errors(poses[j], q_gt[:, j], t_gt[:, j])
            t_errs.append(te.cpu())
            r_errs.append(re.cpu())
            r_vecs.append(rotation_error_vector(poses[j][0], q_gt[:, j]).detach().cpu())
            t_vecs.append((poses[j][1] - t_gt[:, j]).detach().cpu())
    net.train()
    if not losses:
        return {}
    return {"val_loss": float(np.mean(losses)), "val_t_err_m": float(torch.cat(t_errs).mean()),
            "val_r_err_deg": float(torch.cat(r_errs).mean()),
            "val_r_bias_deg": [round(float(x), 5) for x in torch.cat(r_vecs).mean(0)],
            "val_t_bias_m": [round(float(x), 5) for x in torch.cat(t_vecs).mean(0)]}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dslo_train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--cache", help="folder of preprocessed caches (python -m dslo_train.cache)")
    src.add_argument("--kitti-root", help="KITTI layout root (sequences/NN/velodyne, poses/NN.txt), read live")
    ap.add_argument("--train-seqs", default="00,01,02,03,04,05,06")
    ap.add_argument("--val-seqs", default="07,08,09,10")
    ap.add_argument("--out", required=True, help="run folder: last.pt, best.pt, log.jsonl")
    ap.add_argument("--config", default="full", help="full, small, sim2048 or a config .json")
    ap.add_argument("--batch-size", type=int, default=8, help="per process")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--lr-decay", type=float, default=0.7)
    ap.add_argument("--lr-decay-epochs", type=int, default=26)
    ap.add_argument("--lr-min", type=float, default=1e-5)
    ap.add_argument("--chain-rotation-weight", type=float, default=0.0,
                    help="add this times the chain's accumulated rotation error (dslo_train.chain_loss, scaled "
                         "by exp(-s_q)) to the loss, against the bias a frame; 0: the reference's loss alone")
    ap.add_argument("--warmup-steps", type=int, default=0,
                    help="ramp the learning rate linearly over the run's first N optimizer steps (0: none); "
                         "counted by the run's step, so a resume continues the ramp")
    ap.add_argument("--chain", type=int, default=2,
                    help="consecutive pairs a sample, the state relayed through them (2: docs/network.md's "
                         "three frames; more: layer_graph.md A10)")
    ap.add_argument("--no-temporal", action="store_true",
                    help="relay no state along a chain (every pair's LSTM state zero): train the stream the "
                         "engine runs by default (OdometryOptions::temporal off)")
    ap.add_argument("--bptt", type=int, default=0,
                    help="cut the gradient through the relayed state every this many relays (0: never)")
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--epoch-samples", type=int, default=0,
                    help="samples an epoch (0: the whole training set); the lr schedule counts these epochs")
    ap.add_argument("--time-budget", type=float, default=0.0, help="seconds; stop with a checkpoint (0: none)")
    ap.add_argument("--ckpt-every", type=float, default=600.0, help="seconds between checkpoints")
    ap.add_argument("--val-batches", type=int, default=8)
    ap.add_argument("--ema", type=float, default=0.0,
                    help="keep an exponential moving average of the weights with this decay a step (e.g. 0.998; "
                         "0: none; dslo_train.ema): the validation, best.pt's weights and OUT/ema.pt are the "
                         "average's")
    ap.add_argument("--keep-checkpoints", action="store_true",
                    help="also keep every checkpoint as OUT/step_NNNNNN.pt (for dslo_train.average: a "
                         "checkpoint's bias is one draw; averaging several averages the draws), and with --ema "
                         "the average as OUT/step_NNNNNN.ema.pt")
    ap.add_argument("--val-stream", default=None,
                    help="folder of scan sequences (NN/velodyne, calib.txt, poses.txt) for the --val-seqs, or "
                         "several such folders comma-separated: at every checkpoint the model also runs through "
                         "the C++ stream over them (dslo_train.stream_val: drift against the floor, the mean over "
                         "every sequence of every folder; needs the bindings)")
    ap.add_argument("--best-by", choices=("loss", "drift"), default="loss",
                    help="best.pt: the lowest validation loss, or the lowest stream drift (--val-stream)")
    ap.add_argument("--no-augment", action="store_true")
    ap.add_argument("--mirror", type=float, default=0.0,
                    help="probability that a training sample is mirrored left-right (data.Augmentation.mirror)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads a process")
    ap.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    ap.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    ap.add_argument("--backend", default=None, help="torch.distributed backend (default gloo on CPU, nccl on CUDA)")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    ap.add_argument("--init-weights", default=None,
                    help="start a new run from this weights file (folded, e.g. models/dslo_default.safetensors; "
                         "BatchNorm calibrated on the first training batch: dslo_train.warm_start); "
                         "ignored when --resume finds a checkpoint")
    ap.add_argument("--loss-weights", choices=("equilibrium", "initial"), default="equilibrium",
                    help="with --init-weights: the loss's learned weights s_t, s_q start where the loss is "
                         "lowest for the loaded network on the calibration batch (equilibrium; "
                         "dslo_train.warm_start.equilibrium_loss_weights), or at PoseLoss's initial values "
                         "(0, -2.5), as for random weights")
    ap.add_argument("--max-rss-mb", type=float, default=0.0,
                    help="stop with a checkpoint when the resident set exceeds this (0: no limit)")
    ap.add_argument("--max-vm-gb", type=float, default=0.0,
                    help="hard address-space limit of the process (RLIMIT_AS; 0: none)")
    ap.add_argument("--log-every", type=int, default=10, help="steps between log lines")
    ap.add_argument("--skip-missing", action="store_true",
                    help="leave out sequences whose cache is not (yet) built, with a warning")
    ap.add_argument("--max-steps", type=int, default=0, help="stop after this many optimizer steps (0: none)")
    ap.add_argument("--selection", default="auto", choices=("auto", "native", "torch"),
                    help="FPS/kNN/ball query: the library's kernels (native; auto: when the bindings import "
                         "and the device is the CPU) or dslo_ref's torch code; the same indices")
    ap.add_argument("--layers", default="fast", choices=("fast", "reference"),
                    help="dslo_train.fast's forward (split first layers) or dslo_ref's; the same function")
    ap.add_argument("--products", default="auto", choices=("auto", "torch", "library"),
                    help="the fast layers' MLP products (forward, input and weight gradients) through torch "
                         "or the library's kernels (dslo_train.fast.use_library_products); auto (default): "
                         "whichever a short probe times faster on this machine "
                         "(dslo_train.fast.library_products_faster; python/README.md, Trainer throughput); "
                         "the same function")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    t_start = time.perf_counter()
    if args.max_vm_gb:   # hard backstop: allocations beyond this fail instead of starving the machine
        import resource
        cap = int(args.max_vm_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    torch.set_num_threads(args.threads)
    rank, world, device = setup_distributed(args.backend)
    if args.device:
        device = torch.device(args.device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "log.jsonl"

    def log(rec: dict):
        if rank == 0:
            line = json.dumps(rec)
            print(line, flush=True)
            with open(log_path, "a") as f:
                f.write(line + "\n")

    cfg = named_config(args.config)
    torch.manual_seed(args.seed + rank)
    model = DSLO(copy.deepcopy(cfg)).to(device)
    paths = speed_up(model, device, args.selection, args.layers, args.products)
    loss_fn = PoseLoss().to(device)
    opt = build_optimizer(model, loss_fn, args.lr)
    state = {"epoch": 0, "batch_in_epoch": 0, "samples_in_epoch": 0, "step": 0, "samples": 0,
             "train_seconds": 0.0, "best_val_loss": math.inf}
    resumed_ema = None
    if args.resume and (out / "last.pt").exists():
        ckpt = torch.load(out / "last.pt", map_location=device, weights_only=False)
        if ckpt["config"] != cfg:
            raise ValueError(f"--config {args.config} differs from the checkpoint's config")
        model.load_state_dict(ckpt["model"])
        loss_fn.load_state_dict(ckpt["loss"])
        opt.load_state_dict(ckpt["optimizer"])
        state.update(ckpt["trainer"])
        resumed_ema = ckpt.get("ema")
        log({"event": "resume", **state})
        if state.get("chain", 2) != args.chain:
            # Another chain is another set of samples: the epoch's permutation and the validation
            # loss (a sum over the chain's pairs) change, so the epoch restarts and "best" with it.
            log({"event": "warning", "message": f"chain {state.get('chain', 2)} -> {args.chain}: the epoch "
                 "restarts at its first sample and the best validation loss is reset"})
            state.update(batch_in_epoch=0, samples_in_epoch=0, best_val_loss=math.inf)
    state["chain"] = args.chain
    resumed = args.resume and (out / "last.pt").exists()

    train_set = ChainDataset(load_sequences(args, args.train_seqs.split(","), cfg, log), cfg["num_points"],
                             None if args.no_augment else Augmentation(mirror=args.mirror), seed=args.seed,
                             chain=args.chain)
    val_names = [n for n in args.val_seqs.split(",") if n]
    val_set = ChainDataset(load_sequences(args, val_names, cfg, log), cfg["num_points"], None,
                           chain=args.chain) if val_names else None
    # A fixed, spread-out validation subset: every k-th sample.
    val_loader = None
    if val_set is not None and len(val_set):
        stride = max(1, len(val_set) // max(1, args.val_batches * args.batch_size))
        val_loader = DataLoader(torch.utils.data.Subset(val_set, range(0, len(val_set), stride)),
                                batch_size=args.batch_size, shuffle=False)
    epoch_samples = args.epoch_samples or len(train_set)

    net = ChainForward(model, loss_fn, args.chain, args.bptt, temporal=not args.no_temporal,
                       chain_rotation_weight=args.chain_rotation_weight)
    if args.init_weights and not resumed:
        from torch.utils.data import default_collate
        from .warm_start import equilibrium_loss_weights, unfold_into
        # A batch spread over the training set (every sequence's share), without augmentation
        # draws of its own: the dataset's item for epoch 0.
        stride = max(1, len(train_set) // args.batch_size)
        calib = default_collate([train_set[i] for i in range(0, len(train_set), stride)][:args.batch_size])
        pts, q, t = (calib[k].to(device) for k in ("points", "q_gt", "t_gt"))
        # With the relay: every BatchNorm layer must run once, the relay's too (--no-temporal
        # then leaves them as the file has them).
        calib_net = ChainForward(model, loss_fn, args.chain, args.bptt, temporal=True)
        calib_net.eval()   # no dropout: every layer calibrated on the folded network's own activations
        done = unfold_into(model, args.init_weights, lambda: calib_net(pts, q, t))
        log({"event": "init_weights", "file": args.init_weights, "batchnorm_layers_calibrated": done["layers"],
             "calibration_samples": len(pts)})
        if args.loss_weights == "equilibrium":
            # The chain the run trains (its relay setting), on the same batch, eval mode.
            eq_net = ChainForward(model, loss_fn, args.chain, args.bptt, temporal=not args.no_temporal)
            eq_net.eval()
            eq = equilibrium_loss_weights(loss_fn, lambda: eq_net(pts, q, t)[0])
            log({"event": "loss_weights", "from": "equilibrium", **{k: round(v, 6) for k, v in eq.items()}})
        net.train()
    # After the resume and the warm start: a new average starts from the weights the run starts with.
    ema = WeightEMA(model, args.ema) if args.ema else None
    if ema is not None and resumed_ema is not None:
        ema.load_state_dict(resumed_ema)
    if ema is not None:
        log({"event": "ema", "decay": args.ema, "steps_averaged": ema.steps,
             "resumed": resumed_ema is not None})
    val_stream_dirs = []
    if args.val_stream:
        # Several worlds (comma-separated roots) weigh each of their sequences alike: candidates
        # rank differently on instantaneous and on distorted scans (models/MODEL_CARD.md).
        roots = [Path(r) for r in args.val_stream.split(",") if r]
        val_stream_dirs = [r / n for r in roots for n in val_names]
        missing = [str(d) for d in val_stream_dirs if not (d / "velodyne").is_dir()]
        if missing:
            raise SystemExit(f"--val-stream: no scans in {', '.join(missing)}")
    if args.best_by == "drift" and not val_stream_dirs:
        raise SystemExit("--best-by drift needs --val-stream")
    frozen = net.unused_parameters()
    for p in frozen:
        p.requires_grad_(False)
    if frozen:
        log({"event": "frozen", "parameters": sum(p.numel() for p in frozen),
             "why": "--no-temporal: the relay never runs"})
    if is_distributed():
        net = nn.parallel.DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)
    net.train()
    log({"event": "start", "config": cfg, "train_samples": len(train_set), "chain": args.chain,
         "train_seqs": [s.name for s in train_set.sequences],
         "val_samples": len(val_set) if val_set else 0, "world_size": world, "device": str(device),
         "params": sum(p.numel() for p in model.parameters()), "malloc": malloc_in_use(),
         "args": vars(args), **paths})

    last_ckpt = time.perf_counter()
    description = (f"dslo_train: config {args.config}, chain {args.chain}"
                   f"{', relay off' if args.no_temporal else ''}, train {args.train_seqs} "
                   f"({'cache ' + args.cache if args.cache else 'live ' + args.kitti_root})")

    def checkpoint(final=False):
        nonlocal last_ckpt
        state["train_seconds"] += time.perf_counter() - ckpt_clock[0]
        ckpt_clock[0] = time.perf_counter()
        # With --ema every score is the average's: it is what would be exported.
        def averaged():
            return ema.swapped_in(model) if ema is not None else contextlib.nullcontext()

        with averaged():
            val = validate(net.module if is_distributed() else net, val_loader, device, args.val_batches) \
                if (val_loader is not None and rank == 0) else {}
        if rank == 0:
            desc = description + f", {state['step']} steps, {state['samples']} samples"
            save_checkpoint(out / "last.pt", model, loss_fn, opt, state, desc, ema)
            if args.keep_checkpoints:
                shutil.copyfile(out / "last.pt", out / f"step_{state['step']:06d}.pt")
            if ema is not None:
                save_average(out / "ema.pt", model, loss_fn, ema, desc)
                if args.keep_checkpoints:
                    shutil.copyfile(out / "ema.pt", out / f"step_{state['step']:06d}.ema.pt")
            if val_stream_dirs:
                from dslo_ref.export import export_checkpoint
                from .stream_val import validate_stream
                export_checkpoint(str(out / ("ema.pt" if ema is not None else "last.pt")),
                                  str(out / "val_stream.safetensors"))
                val.update(validate_stream(out / "val_stream.safetensors", val_stream_dirs))
            # "Best" is the lowest validation loss (the training objective of docs/network.md, which
            # weighs rotation and translation: a translation-only criterion preferred early
            # checkpoints with several times the rotation error), or with --best-by drift the
            # lowest drift over whole sequences, which is what the table scores.
            if args.best_by == "drift":
                better = "val_drift" in val and val["val_drift"] < state.get("best_val_drift", math.inf)
            else:
                better = bool(val) and val["val_loss"] < state.get("best_val_loss", math.inf)
            if better:
                state["best_val_drift" if args.best_by == "drift" else "best_val_loss"] = \
                    val["val_drift" if args.best_by == "drift" else "val_loss"]
                drift = f", drift {val['val_drift']:.3f} x the floor" if "val_drift" in val else ""
                # With --ema best.pt's weights are the average that scored (its optimiser state is
                # the run's; runs resume from last.pt).
                with averaged():
                    save_checkpoint(out / "best.pt", model, loss_fn, opt, state,
                                    desc + f", val loss {val['val_loss']:.3f}, t err {val['val_t_err_m']:.4f} m, "
                                    f"r err {val['val_r_err_deg']:.3f} deg" + drift
                                    + (ema.describe() if ema is not None else ""))
                save_checkpoint(out / "last.pt", model, loss_fn, opt, state, desc, ema)
            log({"event": "checkpoint", "final": final, **state, **val})
        last_ckpt = time.perf_counter()

    ckpt_clock = [time.perf_counter()]
    stop = False
    while state["epoch"] < args.epochs and not stop:
        epoch = state["epoch"]
        lr = lr_at_epoch(epoch, args.lr, args.lr_decay, args.lr_decay_epochs, args.lr_min)
        for g in opt.param_groups:
            g["lr"] = lr
        train_set.set_epoch(epoch)
        # The epoch's order: a seeded permutation of the training samples (DistributedSampler
        # splits it over the processes); on resume the batches already done are skipped.
        sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=args.seed,
                                     drop_last=True)
        sampler.set_epoch(epoch)
        order = list(sampler)[: max(1, epoch_samples // world)]
        batches = [order[i:i + args.batch_size] for i in range(0, len(order) - args.batch_size + 1, args.batch_size)]
        state["batch_in_epoch"] = resume_batch(state, args.batch_size, world, log)
        state["samples_in_epoch"] = state["batch_in_epoch"] * args.batch_size * world
        loader = DataLoader(train_set, batch_sampler=batches[state["batch_in_epoch"]:], num_workers=args.workers)
        for batch in loader:
            t0 = time.perf_counter()
            if args.warmup_steps:
                lr = lr_at_epoch(epoch, args.lr, args.lr_decay, args.lr_decay_epochs, args.lr_min) \
                    * warmup_factor(state["step"], args.warmup_steps)
                for g in opt.param_groups:
                    g["lr"] = lr
            loss, pair_losses, samples = train_step(net, opt, batch, device)
            if ema is not None:
                ema.update(model)
            state["step"] += 1
            state["batch_in_epoch"] += 1
            state["samples"] += samples * world
            state["samples_in_epoch"] += samples * world
            dt = time.perf_counter() - t0
            if state["step"] % args.log_every == 0 or state["step"] <= 3:
                log({"event": "step", "step": state["step"], "epoch": epoch, "lr": lr, "loss": loss.item(),
                     "pair_losses": [round(float(x), 4) for x in pair_losses], "s_t": loss_fn.s_t.item(),
                     "s_q": loss_fn.s_q.item(), "sec": round(dt, 3), "rss_mb": round(rss_mb())})
            elapsed = time.perf_counter() - t_start
            out_of_time = args.time_budget and elapsed + 2 * dt > args.time_budget
            out_of_steps = args.max_steps and state["step"] >= args.max_steps
            over_memory = args.max_rss_mb and rss_mb() > args.max_rss_mb
            if over_memory:
                log({"event": "warning", "message": f"RSS {rss_mb():.0f} MB > --max-rss-mb {args.max_rss_mb}: stopping"})
            stop_here = bool(out_of_time or out_of_steps or over_memory)
            if is_distributed():   # every process must leave the loop at the same step
                flag = torch.tensor([int(stop_here)], device=device)
                dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                stop_here = bool(flag.item())
            if stop_here:
                stop = True
                break
            if time.perf_counter() - last_ckpt > args.ckpt_every:
                checkpoint()
        if not stop:
            state["epoch"] += 1
            state["batch_in_epoch"] = 0
            state["samples_in_epoch"] = 0
    checkpoint(final=True)
    if is_distributed():
        dist.destroy_process_group()
    return 0
