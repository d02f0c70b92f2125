"""A faster training forward of the same network: the reference's parameters and function,
computed with fewer operations (issue 14, measured by `python -m dslo_train.bench --variants`).

    model = DSLO(cfg)          # the definition (dslo_ref), its parameters and state_dict
    accelerate(model)          # the same module, its MLPs computed as below; undo: accelerate(model, False)

What changes, and why it is the same function (tests/python/test_train_fast.py checks the loss
and every parameter's gradient against the reference's autograd):
- Split first layers (as the C++ engine does). A grouped MLP input is a concatenation of blocks
  (dslo_ref.layers.Part): per pair, per query point (the same for its k pairs), or rows gathered
  from a smaller set. W [a, b, c] = W_a a + W_b b + W_c c, so the first layer runs on each
  block where it is smallest: a point block once per point, a gathered block once per source row,
  then gathered; the (B, n, k, C_total) input is never built. Only the rounding order changes.
- BatchNorm (batch statistics) + ReLU of every MLP layer in training in one autograd function
  whose forward and backward are the library's C++ kernels (kernels/batchnorm.hpp, through the
  bindings: `dslo.batchnorm_relu_forward` / `_backward`): two passes over the activations
  forward and two backward (the ReLU's mask recomputed from the input), against torch's
  separate BatchNorm and ReLU. Used for float32 CPU tensors when the bindings import (use_fused_batchnorm);
  otherwise, and in eval mode, torch's BatchNorm and ReLU as in the reference.
- The last layer and the max over the k neighbours that follows it (MLP.forward_parts_max: set
  abstraction, set upconv, the coarse set abstraction) in one more such function
  (`dslo.batchnorm_relu_max_forward` / `_backward`): y = relu(bn(x)) is rounded as above but
  never written, only its maximum and the first row reaching it (torch's max picks the first
  too); the backward sends the gradient to that row without building the dense (B, n, k, C)
  gradient of the max. The same values; the gradient sums change order only.
- Where faster (use_library_products; `train.py --products auto|library`), the MLPs' products
  x W^T, the backward's dy W and the weight gradient dy^T x through the library's kernels
  (kernels/dense.hpp: libxsmm JIT kernels, `dslo.linear`, `dslo.linear_weight_gradient`).
  Which is faster depends on the machine: on a Zen 5 core torch's MKL products ran at 45-80
  GFLOP/s at these shapes and the library's at 94-170 (the weight gradients: 4-82 against
  63-178); on the earlier Zen 3 machines torch's reached ~95-150 and libxsmm's 75-84
  (python/README.md, "Trainer throughput"), so the trainer times both at the start
  (library_products_faster). The same sums, in another order.

Only MLP (the 1x1-convolution stacks) changes class; parameters, buffers and names stay, so a
checkpoint of an accelerated model is a checkpoint of the reference model.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F

from dslo_ref.layers import MLP, MLPLayer, Part, parts_k

# The `dslo` module when the fused BatchNorm + ReLU is on (use_fused_batchnorm).
_kernels = None
# The `dslo` module when the MLPs' products go through the library (use_library_products).
_products = None


def use_fused_batchnorm(enabled: bool = True) -> bool:
    """Fused BatchNorm + ReLU through the bindings (needs `import dslo`). -> the previous setting."""
    global _kernels
    previous = _kernels is not None
    if enabled:
        import dslo  # ImportError names the missing module: scripts/install_bindings.sh
        _kernels = dslo
    else:
        _kernels = None
    return previous


def use_library_products(enabled: bool = True) -> bool:
    """The MLPs' products through the library's dense kernel (needs `import dslo`). -> the
    previous setting."""
    global _products
    previous = _products is not None
    if enabled:
        import dslo  # ImportError names the missing module: scripts/install_bindings.sh
        _products = dslo
    else:
        _products = None
    return previous


# (rows, in, out) of the trainer's layers that `library_products_faster` times: a sim2048 step's
# largest products (python/README.md, "Trainer throughput").
_PROBE_SHAPES = ((16384, 64, 128), (12288, 128, 64), (16384, 3, 128))


def library_products_faster(repeats: int = 5) -> tuple:
    """Whether the library's products (use_library_products) beat torch's on this machine: one
    layer's forward, input gradient and weight gradient at each of _PROBE_SHAPES, both ways,
    alternated, the median of `repeats` rounds, at torch's thread count (~0.1-0.3 s in all): what
    `python -m dslo_train --products auto` decides by (which is faster differs by machine: this
    module's docstring). -> (library faster, {"torch": s, "library": s} a round). Needs the
    bindings (ImportError otherwise)."""
    import statistics
    import time
    import dslo
    threads = torch.get_num_threads()
    g = torch.Generator().manual_seed(0)
    cases = []
    for rows, n_in, n_out in _PROBE_SHAPES:
        x, dy = torch.randn(rows, n_in, generator=g), torch.randn(rows, n_out, generator=g)
        w = torch.randn(n_out, n_in, generator=g)
        cases.append((x, dy, w, w.t().contiguous(), torch.empty(rows, n_out),
                      torch.empty(rows, n_in), torch.empty(n_out, n_in)))

    def with_torch():
        for x, dy, w, _, _, _, _ in cases:
            torch.mm(x, w.t())
            torch.mm(dy, w)
            torch.mm(dy.t(), x)

    def with_library():
        for x, dy, w, wt, y, dx, dw in cases:
            dslo.linear(x, w, wt, None, y, num_threads=threads)
            dslo.linear(dy, wt, w, None, dx, num_threads=threads)
            dslo.linear_weight_gradient(dy, x, dw, num_threads=threads)

    times = {"torch": [], "library": []}
    with torch.no_grad():
        with_torch(), with_library()             # first calls: JIT, page faults
        for _ in range(repeats):
            for name, fn in (("torch", with_torch), ("library", with_library)):
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    return med["library"] < med["torch"], med


# The library's product takes weights of at most this many floats (kernels::kMaxProductFloats);
# larger ones go through torch.
_MAX_PRODUCT_FLOATS = 32768


class _LibraryLinear(torch.autograd.Function):
    """acc + x W^T + b on x (m, in) float32, W (out, in), b (out) or None, acc (m, out) or None:
    the forward, the input gradient dy W and the weight gradient dy^T x through the library's
    kernels (kernels/dense.hpp: linear, linear_weight_gradient), the bias gradient through torch.
    The weight gradient's reduction over 10^3-10^5 rows ran at 63-178 GFLOP/s through the library
    on a Zen 5 core against 4-82 through torch's MKL (python/README.md, "Trainer throughput")."""

    @staticmethod
    def forward(ctx, x, weight, bias, acc):
        x = x.contiguous()
        w = weight.detach().contiguous()
        wt = w.t().contiguous()
        b = None if bias is None else bias.detach().contiguous()
        threads = torch.get_num_threads()
        if acc is None:
            y = x.new_empty(x.shape[0], w.shape[0])
            _products.linear(x.detach(), w, wt, b, y, num_threads=threads)
        else:
            y = acc.detach().contiguous().clone()
            _products.linear(x.detach(), w, wt, b, y, accumulate=True, num_threads=threads)
        ctx.save_for_backward(x, w, wt)
        ctx.has_bias, ctx.has_acc = bias is not None, acc is not None
        return y

    @staticmethod
    def backward(ctx, dy):
        x, w, wt = ctx.saved_tensors
        dy = dy.contiguous()
        dx = dw = db = dacc = None
        if ctx.needs_input_grad[0]:
            # dx = dy W: the same product with W^T as the weight (and W as its transpose).
            dx = dy.new_empty(dy.shape[0], w.shape[1])
            _products.linear(dy, wt, w, None, dx, num_threads=torch.get_num_threads())
        if ctx.needs_input_grad[1]:
            dw = torch.empty_like(w)
            _products.linear_weight_gradient(dy, x, dw, num_threads=torch.get_num_threads())
        if ctx.has_bias and ctx.needs_input_grad[2]:
            db = dy.sum(dim=0)
        if ctx.has_acc and ctx.needs_input_grad[3]:
            dacc = dy
        return dx, dw, db, dacc


def _library_applies(x: torch.Tensor, weight: torch.Tensor) -> bool:
    return (_products is not None and x.dtype == torch.float32 and x.device.type == "cpu"
            and x.numel() > 0 and weight.numel() <= _MAX_PRODUCT_FLOATS)


def _linear(x: torch.Tensor, weight: torch.Tensor, bias=None) -> torch.Tensor:
    """F.linear(x, weight, bias) on x (..., in): through the library's product where
    use_library_products is on and applies, else torch's."""
    if not _library_applies(x, weight):
        return F.linear(x, weight, bias)
    y = _LibraryLinear.apply(x.reshape(-1, x.shape[-1]), weight, bias, None)
    return y.reshape(x.shape[:-1] + (weight.shape[0],))


def _add_linear(acc, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """acc + x W^T (acc None: x W^T) on a pair block x (B, n, k, in), as torch.mm / torch.addmm,
    or through the library's product where use_library_products is on and applies."""
    x2 = x.reshape(-1, x.shape[-1])
    out_shape = x.shape[:-1] + (weight.shape[0],)
    a2 = None if acc is None else acc.reshape(-1, weight.shape[0])
    if _library_applies(x, weight):
        return _LibraryLinear.apply(x2, weight, None, a2).reshape(out_shape)
    y = torch.mm(x2, weight.t()) if a2 is None else torch.addmm(a2, x2, weight.t())
    return y.reshape(out_shape)


class _BatchNormReLU(torch.autograd.Function):
    """relu(batch_norm(x, batch statistics)) on x (m, c) float32; also returns the batch's mean
    and biased variance (for the running statistics, not differentiable)."""

    @staticmethod
    def forward(ctx, x, weight, bias, eps: float):
        x = x.contiguous()
        m, c = x.shape
        y = torch.empty_like(x)
        mean, var, invstd = (x.new_empty(c) for _ in range(3))
        w, b = weight.detach().contiguous(), bias.detach().contiguous()
        _kernels.batchnorm_relu_forward(x.detach(), w, b, eps, y, mean, var, invstd,
                                        num_threads=torch.get_num_threads())
        ctx.save_for_backward(x, mean, invstd, w, b)
        ctx.mark_non_differentiable(mean, var)
        return y, mean, var

    @staticmethod
    def backward(ctx, dy, _dmean, _dvar):
        x, mean, invstd, w, b = ctx.saved_tensors
        dx = torch.empty_like(x)
        dweight, dbias = torch.empty_like(w), torch.empty_like(w)
        _kernels.batchnorm_relu_backward(dy.contiguous(), x.detach(), mean, invstd, w, b, dx, dweight, dbias,
                                         num_threads=torch.get_num_threads())
        return dx, dweight, dbias, None


class _BatchNormReLUMax(torch.autograd.Function):
    """max over k of relu(batch_norm(x)) on x (groups, k, c) float32, statistics over all groups * k
    rows, without writing the (groups, k, c) activations; also returns the batch's mean and biased
    variance. The backward passes the gradient to the first row of each maximum, as torch's max
    does, and never builds the dense (groups, k, c) gradient of the max."""

    @staticmethod
    def forward(ctx, x, weight, bias, eps: float):
        x = x.contiguous()
        groups, _, c = x.shape
        out = x.new_empty(groups, c)
        arg = torch.empty(groups, c, dtype=torch.int32)
        mean, var, invstd = (x.new_empty(c) for _ in range(3))
        w, b = weight.detach().contiguous(), bias.detach().contiguous()
        _kernels.batchnorm_relu_max_forward(x.detach(), w, b, eps, out, arg, mean, var, invstd,
                                            num_threads=torch.get_num_threads())
        ctx.save_for_backward(x, arg, mean, invstd, w, b)
        ctx.mark_non_differentiable(mean, var)
        return out, mean, var

    @staticmethod
    def backward(ctx, dout, _dmean, _dvar):
        x, arg, mean, invstd, w, b = ctx.saved_tensors
        dx = torch.empty_like(x)
        dweight, dbias = torch.empty_like(w), torch.empty_like(w)
        _kernels.batchnorm_relu_max_backward(dout.contiguous(), arg, x.detach(), mean, invstd, w, b, dx,
                                             dweight, dbias, num_threads=torch.get_num_threads())
        return dx, dweight, dbias, None


def _fused_applies(bn, y: torch.Tensor) -> bool:
    return (_kernels is not None and bn.training and bn.affine and bn.track_running_stats
            and y.dtype == torch.float32 and y.device.type == "cpu" and y.numel() > y.shape[-1])


def _track(bn, mean: torch.Tensor, var: torch.Tensor, m: int) -> None:
    """BatchNorm's running statistics after a training batch of m rows (nn.BatchNorm's rule:
    momentum, or the cumulative mean when momentum is None; the unbiased variance)."""
    with torch.no_grad():
        bn.num_batches_tracked.add_(1)
        factor = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
        bn.running_mean.mul_(1.0 - factor).add_(mean, alpha=factor)
        bn.running_var.mul_(1.0 - factor).add_(var * (m / (m - 1)), alpha=factor)


def _fused_bn_relu(bn, y2d: torch.Tensor) -> torch.Tensor:
    """What bn(y2d) then relu does in training, running statistics included."""
    out, mean, var = _BatchNormReLU.apply(y2d, bn.weight, bn.bias, bn.eps)
    _track(bn, mean, var, y2d.shape[0])
    return out


def _gather_rows(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, m, C), idx (B, n, k) -> (B, n, k, C): gather_points through one index_select on the
    flattened rows (its backward is one index_add over rows, where gather's is a scatter_add over
    an index expanded to every channel; not timed apart)."""
    B, m, C = x.shape
    offset = (torch.arange(B, device=idx.device) * m).view(B, *([1] * (idx.dim() - 1)))
    rows = (idx + offset).reshape(-1)
    return x.reshape(B * m, C).index_select(0, rows).reshape(idx.shape + (C,))


def _bn_relu(layer: MLPLayer, y: torch.Tensor) -> torch.Tensor:
    """The layer's BatchNorm (when unfolded) and ReLU on y (..., C), as MLPLayer.forward does."""
    if layer.bn is not None:
        shape = y.shape
        if _fused_applies(layer.bn, y):
            return _fused_bn_relu(layer.bn, y.reshape(-1, shape[-1])).reshape(shape)
        y = layer.bn(y.reshape(-1, shape[-1])).reshape(shape)
    return F.relu(y)


def _bn_relu_max(layer: MLPLayer, y: torch.Tensor) -> torch.Tensor:
    """_bn_relu on y (B, n, k, C), then the maximum over k -> (B, n, C): fused in one kernel where
    the fused BatchNorm applies (the activations are never written), else as the reference."""
    if layer.bn is not None and _fused_applies(layer.bn, y):
        B, n, k, C = y.shape
        out, mean, var = _BatchNormReLUMax.apply(y.reshape(B * n, k, C), layer.bn.weight, layer.bn.bias,
                                                 layer.bn.eps)
        _track(layer.bn, mean, var, B * n * k)
        return out.reshape(B, n, C)
    return _bn_relu(layer, y).max(dim=2).values


class FastMLP(MLP):
    """MLP with the first layer split over the input's blocks (forward_parts), and the last layer
    fused with the max over the neighbours (forward_parts_max)."""

    def forward_parts(self, parts: Sequence[Part]) -> torch.Tensor:
        return self._grouped(parts, pool=False)

    def forward_parts_max(self, parts: Sequence[Part]) -> torch.Tensor:
        return self._grouped(parts, pool=True)

    def _grouped(self, parts: Sequence[Part], pool: bool) -> torch.Tensor:
        first = self[0]
        w = first.conv.weight                                      # (out, C_total)
        cols, col = [], 0
        for p in parts:
            if p.kind not in ("pair", "point", "gathered"):
                raise ValueError(f"unknown part kind {p.kind!r}")
            cols.append(w[:, col:col + p.x.shape[-1]])
            col += p.x.shape[-1]
        if col != w.shape[1]:
            raise ValueError(f"parts have {col} channels, the first layer takes {w.shape[1]}")
        # Summed without an in-place update of a view: autograd would record that as CopySlices,
        # whose backward clones and copies the whole (B, n, k, H) gradient (128 M elements a
        # sim2048 step; the step x1.01 without it, in an A/B). The bias and the point blocks (once
        # per query point) go into one small (B, n, 1, H) term first; the gathered blocks are
        # gathered rows (a fresh tensor); the pair blocks are added by addmm; the point term, when
        # there is one, is one out-of-place broadcast add at the end.
        parts_k(parts)   # a grouped input has a pair or gathered block (raises otherwise)
        point_term = first.conv.bias
        for p, wp in zip(parts, cols):
            if p.kind == "point":
                y = _linear(p.x, wp).unsqueeze(2)                  # broadcast over the k pairs
                point_term = y if point_term is None else point_term + y
        acc = None
        for p, wp in zip(parts, cols):
            if p.kind == "gathered":
                y = _gather_rows(_linear(p.x, wp), p.idx)
                acc = y if acc is None else acc + y
        for p, wp in zip(parts, cols):
            if p.kind == "pair":
                acc = _add_linear(acc, p.x, wp)
        if point_term is not None:
            acc = acc + point_term
        layers = list(self)
        y = acc
        for i, layer in enumerate(layers):
            if i > 0:
                y = _linear(y, layer.conv.weight, layer.conv.bias)
            if pool and i == len(layers) - 1:
                return _bn_relu_max(layer, y)
            y = _bn_relu(layer, y)
        return y

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self:
            x = _bn_relu(layer, _linear(x, layer.conv.weight, layer.conv.bias))
        return x


def accelerate(model: torch.nn.Module, enabled: bool = True) -> torch.nn.Module:
    """Switch every MLP of `model` to the faster forward (enabled) or back to the reference's.
    In place; returns the model."""
    cls_from, cls_to = (MLP, FastMLP) if enabled else (FastMLP, MLP)
    for m in model.modules():
        if type(m) is cls_from:
            m.__class__ = cls_to
    return model
