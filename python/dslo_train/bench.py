"""Trainer throughput: samples/s of the trainer's training step, the share of each part, peak RSS.

    PYTHONPATH=python .venv/bin/python -m dslo_train.bench [--config sim2048] [--chain 6] [--batch 4]
        [--threads 1] [--warmup 3] [--steps 5] [--profile-steps 1] [--data auto|cache|sim|synthetic]
        [--variants baseline[,NAME...]] [--json]

The step is the one `python -m dslo_train` runs (dslo_train/train.py's loop): the batch to the
device, ChainForward (the chain's pairs as a stream, then the skip pair, the losses summed),
zero_grad, backward, Adam step; the model in train mode. The inputs are prepared before any step is timed (data loading is measured apart and
is not in samples/s), from the first source that exists:
  cache      data/cache/07.npy (the trainer's --cache path, CachedSequence),
  sim        data/sim_full/sequences/07 (simulated scans, the trainer's --kitti-root path,
             LiveSequence: preprocessed on the fly),
  synthetic  random scans of the config's shape, random small motions (no files needed).
Training augmentation is on (the trainer's default) for cache and sim.

Timing: `--warmup` steps, then `--steps` timed steps without the profiler: samples/s is batch /
the median step time. Then `--profile-steps` more steps under torch.profiler; each op's self CPU
time is put in one group (below), the share being of the sum of all self CPU times. FPS and kNN
are labelled by scope (every op inside dslo_ref's farthest_point_sample, knn or ball_query as
called by the model), the optimizer by scope (zero_grad + Adam step), the rest by op name. The
profiler adds a cost to each of the ~10^5 small ops, so the profiled step is slower than the
timed ones; its shares, not its seconds, are what it is for.

Peak RSS is the process's ru_maxrss (data preparation included). `--variants` runs several
step builders (VARIANTS) on the same batches in one process, so a faster trainer is compared to
today's in the same run: by default interleaved (every variant built, then the timed steps
alternate between them in a rotating order, each round on the same batch), and the ratio to the
first variant is the median of the paired per-round ratios, of wall and of process CPU time (on
a shared machine whose speed drifts, the paired ratio is the figure to trust). `--sequential`
runs one variant after another instead, so that each one's peak RSS is its own (interleaved, it
is the process's peak so far).
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import datetime
import json
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from dslo_ref.loss import PoseLoss
from dslo_ref.model import DSLO

from . import train as train_mod
from .data import Augmentation, CachedSequence, ChainDataset, KittiSequence, LiveSequence, chain_pairs

ROOT = Path(__file__).resolve().parents[2]

GROUPS = ("matrix products", "BatchNorm fwd+bwd", "kNN/topk", "FPS", "ReLU fwd+bwd", "gather/index",
          "max/reductions", "cat/copy", "optimizer", "other")

_MATMUL = ("mm", "addmm", "bmm", "matmul", "baddbmm", "addmv", "mv", "dot", "linear", "addbmm")
_RELU = ("relu", "relu_", "threshold_backward", "threshold", "clamp_min", "clamp_min_")
_GATHER = ("gather", "scatter", "scatter_", "scatter_add", "scatter_add_", "index", "index_select",
           "index_put_", "index_put", "_index_put_impl_", "index_add_", "index_add", "take_along_dim",
           "take", "embedding", "masked_select", "masked_fill_", "masked_fill", "index_fill_")
_REDUCE = ("max", "min", "amax", "amin", "argmax", "argmin", "sum", "mean", "norm", "linalg_vector_norm",
           "softmax", "_softmax", "_softmax_backward_data", "log_softmax", "_log_softmax", "prod", "var",
           "std", "cumsum", "logsumexp", "max_pool1d", "max_pool2d", "maximum", "minimum", "any", "all")
_COPY = ("cat", "copy_", "clone", "contiguous", "to", "_to_copy", "stack", "repeat", "fill_", "zero_",
         "zeros", "zeros_like", "empty", "empty_like", "empty_strided", "ones", "ones_like", "new_zeros",
         "new_empty", "new_empty_strided", "full", "full_like", "expand_as", "split", "chunk", "narrow")
_BACKWARD_NODE = {"MmBackward0": "matrix products", "AddmmBackward0": "matrix products",
                  "BmmBackward0": "matrix products", "MatmulBackward0": "matrix products",
                  "ReluBackward0": "ReLU fwd+bwd", "GatherBackward0": "gather/index",
                  "IndexBackward0": "gather/index", "MaxBackward0": "max/reductions",
                  "MaxBackward1": "max/reductions", "SumBackward0": "max/reductions",
                  "SumBackward1": "max/reductions", "MeanBackward0": "max/reductions",
                  "MeanBackward1": "max/reductions", "SoftmaxBackward0": "max/reductions",
                  "CatBackward0": "cat/copy", "StackBackward0": "cat/copy", "CloneBackward0": "cat/copy",
                  "ToCopyBackward0": "cat/copy", "CopyBackwards": "cat/copy"}

_SCOPES = {"bench::fps": "FPS", "bench::knn": "kNN/topk", "bench::ball_query": "kNN/topk",
           "bench::optimizer": "optimizer"}


def group_of(name: str) -> str:
    """The group of one profiler event by its name (scopes are handled by the caller)."""
    if name.startswith("Optimizer.") or name.startswith("Optimizer#"):
        return "optimizer"
    prefix = "autograd::engine::evaluate_function: "
    if name.startswith(prefix):
        name = name[len(prefix):]
    if "batch_norm" in name or "BatchNorm" in name:
        return "BatchNorm fwd+bwd"
    if "_LibraryLinear" in name:   # dslo_train.fast's products through the library's kernels
        return "matrix products"
    if name in _BACKWARD_NODE:
        return _BACKWARD_NODE[name]
    op = name[len("aten::"):] if name.startswith("aten::") else None
    if op is None:
        return "other"
    if op in _MATMUL:
        return "matrix products"
    if op in ("topk", "sort", "argsort"):
        return "kNN/topk"
    if op in _RELU:
        return "ReLU fwd+bwd"
    if op in _GATHER:
        return "gather/index"
    if op in _REDUCE:
        return "max/reductions"
    if op in _COPY:
        return "cat/copy"
    return "other"


def peak_rss_mb() -> float:
    """The process's peak resident set [MB] (ru_maxrss: KiB on Linux, bytes on macOS)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 2**20 if sys.platform == "darwin" else r / 1024


# ---- inputs --------------------------------------------------------------------------------------
def make_batches(cfg: dict, chain: int, batch: int, count: int, data: str, seed: int = 0):
    """-> (list of `count` batches {points, q_gt, t_gt}, the source used, seconds a sample to load)."""
    n = cfg["num_points"]
    cache = ROOT / "data" / "cache" / "07"
    sim = ROOT / "data" / "sim_full" / "sequences" / "07"
    if data == "auto":
        data = "cache" if cache.with_name("07.npy").exists() else \
            "sim" if (sim / "velodyne").is_dir() else "synthetic"
    t0 = time.perf_counter()
    if data == "synthetic":
        g = torch.Generator().manual_seed(seed)
        P = len(chain_pairs(chain))
        out = []
        for _ in range(count):
            pts = torch.rand(batch, chain + 1, n, 3, generator=g) * torch.tensor([80.0, 4.0, 80.0]) \
                - torch.tensor([40.0, 2.5, 0.0])
            q = torch.cat([torch.ones(batch, P, 1), 0.01 * torch.randn(batch, P, 3, generator=g)], -1)
            out.append({"points": pts, "q_gt": q / q.norm(dim=-1, keepdim=True),
                        "t_gt": torch.tensor([0.0, 0.0, 1.0]) + 0.1 * torch.randn(batch, P, 3, generator=g)})
        source = "synthetic (random scans of the config's shape)"
    else:
        if data == "cache":
            seq, source = CachedSequence(cache), f"cache {cache.relative_to(ROOT)}.npy (trainer's --cache path)"
        elif data == "sim":
            seq = LiveSequence(KittiSequence(sim), cfg)
            source = f"simulated scans {sim.relative_to(ROOT)} (trainer's --kitti-root path, preprocessed live)"
        else:
            raise ValueError(f"unknown --data {data!r}")
        ds = ChainDataset([seq], n, Augmentation(), seed=seed, chain=chain)
        rng = np.random.default_rng(seed)
        picks = rng.choice(len(ds), size=count * batch, replace=count * batch > len(ds))
        loader = torch.utils.data.DataLoader(ds, batch_size=batch, sampler=[int(i) for i in picks])
        out = list(loader)
    load_s = (time.perf_counter() - t0) / (count * batch)
    return out, source, load_s


# ---- step builders (VARIANTS) --------------------------------------------------------------------
def build_step(cfg: dict, chain: int, device: torch.device, seed: int = 0, lr: float = 1e-3,
               native_selection: bool = False, fast_layers: bool = False, fused_batchnorm: bool = True,
               library_products: bool = False):
    """A trainer step: dslo_train/train.py's own build_optimizer and train_step (single process),
    with the library's selection kernels (native_selection) and dslo_train.fast's layers
    (fast_layers) or the reference's, the MLPs' products through the library's
    (library_products; dslo_train.fast.use_library_products). -> step(batch) -> loss (float); the returned callable has
    .label_scopes() (a context manager)."""
    from dslo_ref import selection
    from . import fast
    torch.manual_seed(seed)
    model = DSLO(copy.deepcopy(cfg)).to(device)
    chosen = train_mod.speed_up(model, device, "native" if native_selection else "torch",
                                "fast" if fast_layers else "reference",
                                "library" if library_products and fast_layers else "torch")
    fused = chosen["batchnorm"] == "fused" and fused_batchnorm
    loss_fn = PoseLoss().to(device)
    opt = train_mod.build_optimizer(model, loss_fn, lr)
    net = train_mod.ChainForward(model, loss_fn, chain, 0)
    net.train()
    labels = {"on": False}

    def optimizer_scope():
        return torch.profiler.record_function("bench::optimizer") if labels["on"] else contextlib.nullcontext()

    def step(batch) -> float:
        selection.use_native_selection(native_selection)   # process-wide switches: set per step
        fast.use_fused_batchnorm(fused)
        fast.use_library_products(library_products and fast_layers)
        loss, _, _ = train_mod.train_step(net, opt, batch, device, optimizer_scope)
        return loss.item()

    @contextlib.contextmanager
    def label_scopes():
        """Wrap the selections the model calls in record_function scopes (profiled steps only)."""
        import dslo_ref.layers as ref_layers
        import dslo_ref.model as ref_model
        saved = []
        for mod in (ref_model, ref_layers):
            for attr, scope in (("farthest_point_sample", "bench::fps"), ("knn", "bench::knn"),
                                ("ball_query", "bench::ball_query")):
                fn = getattr(mod, attr, None)
                if fn is None:
                    continue

                def labelled(*a, _fn=fn, _scope=scope, **k):
                    with torch.profiler.record_function(_scope):
                        return _fn(*a, **k)
                saved.append((mod, attr, fn))
                setattr(mod, attr, labelled)
        # group() in dslo_ref.model calls selection's own knn / ball_query: label those too.
        import dslo_ref.selection as sel
        for attr, scope in (("knn", "bench::knn"), ("ball_query", "bench::ball_query")):
            fn = getattr(sel, attr)

            def labelled(*a, _fn=fn, _scope=scope, **k):
                with torch.profiler.record_function(_scope):
                    return _fn(*a, **k)
            saved.append((sel, attr, fn))
            setattr(sel, attr, labelled)
        labels["on"] = True
        try:
            yield
        finally:
            labels["on"] = False
            for mod, attr, fn in reversed(saved):
                setattr(mod, attr, fn)

    step.label_scopes = label_scopes
    return step


def _variant(**options):
    return lambda cfg, chain, device, seed=0: build_step(cfg, chain, device, seed, **options)


# baseline is today's trainer as it was before issue 14 (the reference's selection and layers);
# `python -m dslo_train` runs "fast_library" or "fast", whichever products its start-up probe
# times faster on the machine (--products auto, dslo_train.fast.library_products_faster).
VARIANTS = {"baseline": _variant(),
            "native_selection": _variant(native_selection=True),
            "split": _variant(native_selection=True, fast_layers=True, fused_batchnorm=False),
            "fast": _variant(native_selection=True, fast_layers=True),
            "fast_library": _variant(native_selection=True, fast_layers=True, library_products=True)}


# ---- profile grouping ----------------------------------------------------------------------------
def group_profile(prof, other: dict | None = None) -> dict:
    """Self CPU time [s] a group over the profiled events (scope first, then op name); `other`,
    when given, collects the self CPU time [s] of each op name that went to "other"."""
    totals = dict.fromkeys(GROUPS, 0.0)
    for ev in prof.events():
        if ev.name in _SCOPES:
            g = _SCOPES[ev.name]
        else:
            g, p = None, ev.cpu_parent
            while p is not None:
                if p.name in _SCOPES:
                    g = _SCOPES[p.name]
                    break
                p = p.cpu_parent
            if g is None:
                g = group_of(ev.name)
        totals[g] += ev.self_cpu_time_total / 1e6
        if other is not None and g == "other":
            other[ev.name] = other.get(ev.name, 0.0) + ev.self_cpu_time_total / 1e6
    return totals


def _profile(step, batches_iter, profile_steps: int) -> dict:
    from torch.profiler import ProfilerActivity, profile
    with step.label_scopes():
        t0 = time.perf_counter()
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(profile_steps):
                step(next(batches_iter))
        prof_wall = (time.perf_counter() - t0) / profile_steps
    other = {}
    totals = group_profile(prof, other)
    total = sum(totals.values())
    top = sorted(other.items(), key=lambda kv: -kv[1])[:6]
    return {"steps": profile_steps, "wall_s_per_step": prof_wall,
            "self_cpu_s_per_step": total / profile_steps,
            "ops_per_step": len(prof.events()) / profile_steps,
            "groups_s_per_step": {g: v / profile_steps for g, v in totals.items()},
            "shares": {g: (v / total if total else 0.0) for g, v in totals.items()},
            "other_top_s_per_step": {k: v / profile_steps for k, v in top}}


def _cycle(batches, start: int = 0):
    i = start
    while True:
        yield batches[i % len(batches)]
        i += 1


def run_variants(names: list, cfg: dict, chain: int, batches: list, warmup: int, steps: int,
                 profile_steps: int, device: torch.device, seed: int, interleave: bool = True) -> list:
    """Time each variant's step. interleave (default): every variant is built first, then the
    timed steps alternate between them (round r runs the variants in an order rotated by r, all
    on the same batch), so that a machine whose speed drifts (other jobs, the host) slows every
    variant alike; each variant's ratio to the first is the median over rounds of the paired
    ratio. Otherwise one variant after another (its own peak RSS is then the process's so far).
    Wall and process CPU time are both recorded."""
    bsz = len(batches[0]["points"])
    order = list(names)
    results = {n: {"variant": n, "times": [], "cpu": [], "sys": [], "faults": [], "losses": []}
               for n in names}
    built = {}

    def timed(n, b):
        u0 = resource.getrusage(resource.RUSAGE_SELF)
        t0, c0 = time.perf_counter(), time.process_time()
        loss = built[n](b)
        results[n]["times"].append(time.perf_counter() - t0)
        results[n]["cpu"].append(time.process_time() - c0)
        u1 = resource.getrusage(resource.RUSAGE_SELF)
        # The kernel's share of the step: mostly page faults of fresh allocations (first touch of
        # pages the allocator got from the kernel), which depend on the heap allocator (malloc).
        results[n]["sys"].append(u1.ru_stime - u0.ru_stime)
        results[n]["faults"].append(u1.ru_minflt - u0.ru_minflt)
        results[n]["losses"].append(loss)

    def warm(n):
        built[n] = VARIANTS[n](cfg, chain, device, seed)
        it = _cycle(batches)
        for _ in range(warmup):
            built[n](next(it))

    if interleave:
        for n in names:
            warm(n)
        for r in range(steps):
            b = batches[(warmup + r) % len(batches)]   # warm-up, timed and profiled steps: distinct batches
            for n in order[r % len(order):] + order[: r % len(order)]:
                timed(n, b)
    out = []
    for n in names:
        if not interleave:
            warm(n)
            for r in range(steps):
                timed(n, batches[(warmup + r) % len(batches)])
        res = results[n]
        med = statistics.median(res["times"]) if res["times"] else float("nan")
        first = results[names[0]]
        row = {"variant": n, "step_s_median": med, "step_s": [round(t, 4) for t in res["times"]],
               "cpu_s_median": statistics.median(res["cpu"]) if res["cpu"] else float("nan"),
               "sys_s_median": statistics.median(res["sys"]) if res["sys"] else float("nan"),
               "minor_faults_median": statistics.median(res["faults"]) if res["faults"] else float("nan"),
               "samples_per_s": bsz / med, "loss_last": res["losses"][-1] if res["losses"] else None,
               "interleaved": interleave}
        if first["times"] and len(first["times"]) == len(res["times"]):
            row["speedup_vs_first_paired"] = statistics.median(
                a / b for a, b in zip(first["times"], res["times"]))
            row["cpu_speedup_vs_first_paired"] = statistics.median(
                a / b for a, b in zip(first["cpu"], res["cpu"]))
        if profile_steps:
            row["profile"] = _profile(built[n], _cycle(batches, warmup + steps), profile_steps)
        row["peak_rss_mb"] = peak_rss_mb()
        if not interleave:
            del built[n]
        out.append(row)
    return out


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dslo_train.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="sim2048", help="full, small, sim2048 or a config .json")
    ap.add_argument("--chain", type=int, default=6)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--profile-steps", type=int, default=1, help="steps under torch.profiler (0: no shares)")
    ap.add_argument("--data", default="auto", choices=("auto", "cache", "sim", "synthetic"))
    ap.add_argument("--distinct", type=int, default=0,
                    help="distinct batches prepared, cycled through (0: one a step)")
    ap.add_argument("--variants", default="baseline", help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--sequential", action="store_true",
                    help="time one variant after another (each one's peak RSS apart) instead of interleaved")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    return ap.parse_args(argv)


def run(argv=None) -> dict:
    """The benchmark as a dict (what --json prints)."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    cfg = train_mod.named_config(args.config)
    names = [v for v in args.variants.split(",") if v]
    for v in names:
        if v not in VARIANTS:
            raise SystemExit(f"unknown variant {v!r} (have {', '.join(VARIANTS)})")
    count = args.distinct or (args.warmup + args.steps + args.profile_steps)
    batches, source, load_s = make_batches(cfg, args.chain, args.batch, count, args.data, args.seed)
    try:
        loadavg = Path("/proc/loadavg").read_text().split()[:3]
    except OSError:
        loadavg = None
    result = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
              "command": " ".join(["python -m dslo_train.bench"] + (sys.argv[1:] if argv is None else list(argv))),
              "config": args.config, "chain": args.chain, "batch": args.batch, "threads": args.threads,
              "warmup": args.warmup, "steps": args.steps, "device": str(device), "data": source,
              "data_load_s_per_sample": load_s, "peak_rss_mb_after_data": peak_rss_mb(), "cpu_count": os.cpu_count(), "loadavg_start": loadavg,
              "torch": torch.__version__, "python": platform.python_version(),
              "malloc": train_mod.malloc_in_use(), "variants": []}
    result["variants"] = run_variants(names, cfg, args.chain, batches, args.warmup, args.steps,
                                      args.profile_steps, device, args.seed, not args.sequential)
    try:
        result["loadavg_end"] = Path("/proc/loadavg").read_text().split()[:3]
    except OSError:
        result["loadavg_end"] = None
    result["peak_rss_mb"] = peak_rss_mb()
    return result


def format_result(r: dict) -> str:
    lines = [f"trainer step: config {r['config']}, chain {r['chain']}, batch {r['batch']}, "
             f"{r['threads']} thread(s), {r['device']}; {r['warmup']} warm-up + {r['steps']} timed steps",
             f"data: {r['data']} ({r['data_load_s_per_sample']:.3f} s a sample to load, not in the step)",
             f"date {r['date']}, load average {r['loadavg_start']} -> {r['loadavg_end']}, "
             f"{r['cpu_count']} CPUs, torch {r['torch']}, malloc {r.get('malloc', 'unknown')}"]
    base = r["variants"][0]["samples_per_s"] if r["variants"] else None
    for v in r["variants"]:
        lines.append("")
        paired = (f", paired x{v['speedup_vs_first_paired']:.2f} wall / x{v['cpu_speedup_vs_first_paired']:.2f} CPU"
                  if "speedup_vs_first_paired" in v else "")
        lines.append(f"[{v['variant']}] {v['samples_per_s']:.3f} samples/s (median step {v['step_s_median']:.3f} s, "
                     f"CPU {v['cpu_s_median']:.3f} s, of it in the kernel {v['sys_s_median']:.3f} s, "
                     f"{v['minor_faults_median']:.0f} page faults; steps {v['step_s']}), "
                     f"x{v['samples_per_s'] / base:.2f} of "
                     f"{r['variants'][0]['variant']}{paired}, peak RSS {v['peak_rss_mb']:.0f} MB"
                     f"{' (process so far)' if v.get('interleaved') else ''}")
        p = v.get("profile")
        if p:
            lines.append(f"  profiled: {p['wall_s_per_step']:.3f} s a step under the profiler, "
                         f"{p['self_cpu_s_per_step']:.3f} s self CPU, {p['ops_per_step']:.0f} events a step")
            for g in sorted(GROUPS, key=lambda g: -p["shares"][g]):
                lines.append(f"  {g:<18} {100 * p['shares'][g]:5.1f} %  {p['groups_s_per_step'][g]:7.3f} s")
            lines.append("  other, largest: " + ", ".join(f"{k} {v:.3f} s" for k, v in p["other_top_s_per_step"].items()))
    lines.append("")
    lines.append(f"peak RSS (process) {r['peak_rss_mb']:.0f} MB ({r['peak_rss_mb_after_data']:.0f} MB after "
                 "torch import and data preparation, before the first step)")
    return "\n".join(lines)


def main(argv=None) -> int:
    r = run(argv)
    as_json = "--json" in (sys.argv[1:] if argv is None else argv)
    print(json.dumps(r, indent=1) if as_json else format_result(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
