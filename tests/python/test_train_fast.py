"""The trainer's faster paths compute the reference's function (issue 14): the library's selection
kernels give dslo_ref.selection's indices, and dslo_train.fast's layers give the reference's loss
and gradients (to float32 rounding: only the order of the sums changes).

The native selection needs the bindings (scripts/install_bindings.sh); scripts/test.sh sets
DSLO_REQUIRE_BINDINGS=1 so that there a missing module fails, elsewhere those tests skip."""
from __future__ import annotations

import os

import pytest
import torch

from dslo_ref import selection as sel
from dslo_ref.loss import PoseLoss
from dslo_ref.model import DSLO
from dslo_train.fast import FastMLP, accelerate
from dslo_train.train import ChainForward

from test_train import TINY_CONFIG

if os.environ.get("DSLO_REQUIRE_BINDINGS") == "1":
    import dslo  # noqa: F401
    HAVE_BINDINGS = True
else:
    try:
        import dslo  # noqa: F401
        HAVE_BINDINGS = True
    except ImportError:
        HAVE_BINDINGS = False
needs_bindings = pytest.mark.skipif(not HAVE_BINDINGS, reason="the bindings are not installed")


@pytest.fixture
def native_selection():
    previous = sel.use_native_selection(True)
    yield
    sel.use_native_selection(previous)


def _point_sets(seed: int):
    """Random points, then the same with ties: a coarse lattice (equal distances) and duplicates."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(3, 300, 3, generator=g) * torch.tensor([40.0, 3.0, 40.0])
    lattice = torch.round(x * 0.5) * 2.0
    lattice[:, 50:80] = lattice[:, 0:30]
    return [x, lattice]


@needs_bindings
@pytest.mark.parametrize("seed", [0, 1])
def test_native_selection_gives_the_reference_indices(seed, native_selection):
    for pts in _point_sets(seed):
        q = pts[:, ::3].contiguous()
        got = (sel.farthest_point_sample(pts, 64), sel.knn(q, pts, 8), sel.knn(q, pts[:, :5], 8),
               sel.ball_query(q, pts, 3.0, 16), sel.ball_query(q, pts, 0.01, 4))
        sel.use_native_selection(False)
        want = (sel.farthest_point_sample(pts, 64), sel.knn(q, pts, 8), sel.knn(q, pts[:, :5], 8),
                sel.ball_query(q, pts, 3.0, 16), sel.ball_query(q, pts, 0.01, 4))
        sel.use_native_selection(True)
        for a, b in zip(got, want):
            assert a.dtype == b.dtype == torch.int64 and a.shape == b.shape
            assert torch.equal(a, b)


@needs_bindings
def test_native_selection_leaves_other_dtypes_to_torch(native_selection):
    pts = _point_sets(0)[0].double()
    idx = sel.knn(pts[:, :10], pts, 4)
    sel.use_native_selection(False)
    assert torch.equal(idx, sel.knn(pts[:, :10], pts, 4))


def _loss_and_grads(model: DSLO, loss_fn: PoseLoss, batch, seed: int):
    torch.manual_seed(seed)           # the heads' dropout draws the same masks in both runs
    net = ChainForward(model, loss_fn, chain=3)
    net.train()
    model.zero_grad(set_to_none=True)
    loss, _, _ = net(*batch)
    loss.backward()
    return loss.detach(), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


def _batch(seed: int):
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(2, 4, TINY_CONFIG["num_points"], 3, generator=g) * torch.tensor([30.0, 3.0, 30.0])
    pts[:, 1:] += torch.tensor([0.0, 0.0, 0.4]) * torch.arange(1, 4).view(1, 3, 1, 1)
    P = 4   # chain 3: three consecutive pairs and the skip pair
    q = torch.cat([torch.ones(2, P, 1), 0.01 * torch.randn(2, P, 3, generator=g)], -1)
    return pts, q / q.norm(dim=-1, keepdim=True), torch.tensor([0.0, 0.0, 0.4]).expand(2, P, 3).clone()


@pytest.mark.parametrize("folded", [False, True])
def test_fast_layers_give_the_reference_loss_and_gradients(folded):
    # In float64, so that what remains is the rounding of a changed order of sums (~1e-16), far
    # below any real difference; float32 BatchNorm over the tiny config's few pairs amplifies
    # rounding to ~1e-3 of a gradient.
    torch.manual_seed(3)
    model = DSLO(TINY_CONFIG, folded=folded).double()
    loss_fn = PoseLoss().double()
    batch = tuple(t.double() for t in _batch(5))
    start = {n: b.clone() for n, b in model.named_buffers()}
    ref_loss, ref_grads = _loss_and_grads(model, loss_fn, batch, seed=11)
    ref_buffers = {n: b.clone() for n, b in model.named_buffers()}
    accelerate(model)
    assert any(type(m) is FastMLP for m in model.modules())
    for n, b in model.named_buffers():   # BatchNorm's running statistics as before the step
        b.copy_(start[n])
    fast_loss, fast_grads = _loss_and_grads(model, loss_fn, batch, seed=11)
    assert torch.allclose(fast_loss, ref_loss, rtol=1e-12, atol=1e-12), (fast_loss, ref_loss)
    assert fast_grads.keys() == ref_grads.keys() and len(ref_grads) > 100
    for n, g in ref_grads.items():
        scale = g.abs().max().item() + 1e-6
        err = (fast_grads[n] - g).abs().max().item()
        assert err <= 1e-9 * scale + 1e-14, f"{n}: max |fast - ref| {err:.3g} against max |ref| {scale:.3g}"
    # BatchNorm's running statistics moved the same way (and moved at all, when unfolded).
    moved = 0
    for n, b in model.named_buffers():
        assert torch.allclose(b.float(), ref_buffers[n].float(), rtol=1e-12, atol=1e-14), n
        moved += not torch.equal(ref_buffers[n], start[n])
    assert moved > 100 if not folded else moved == 0


def test_accelerate_keeps_the_parameters_and_undoes():
    model = DSLO(TINY_CONFIG)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    accelerate(model)
    after = model.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    accelerate(model, False)
    assert not any(type(m) is FastMLP for m in model.modules())


@pytest.mark.parametrize("selection", ["torch", pytest.param("native", marks=needs_bindings)])
def test_trainer_speed_up_reports_what_it_chose(selection):
    from dslo_train import fast
    from dslo_train.train import speed_up
    model = DSLO(TINY_CONFIG)
    try:
        chosen = speed_up(model, "cpu", selection, "fast")
        assert chosen == {"selection": selection, "layers": "fast",
                          "batchnorm": "fused" if HAVE_BINDINGS else "torch", "products": "torch"}
        assert (sel._native is not None) == (selection == "native")
        assert speed_up(model, "cpu", selection, "reference")["batchnorm"] == "torch"
        assert fast._kernels is None and not any(type(m) is FastMLP for m in model.modules())
    finally:
        sel.use_native_selection(False)
        fast.use_fused_batchnorm(False)
    with pytest.raises(ValueError, match="--layers"):
        speed_up(model, "cpu", "torch", "quick")
    with pytest.raises(ValueError, match="--products"):
        speed_up(model, "cpu", "torch", "fast", "blas")
    with pytest.raises(ValueError, match="--layers fast"):
        speed_up(model, "cpu", "torch", "reference", "library")


@needs_bindings
def test_trainer_speed_up_can_take_the_library_products():
    from dslo_train import fast
    from dslo_train.train import speed_up
    model = DSLO(TINY_CONFIG)
    try:
        assert speed_up(model, "cpu", "torch", "fast", "library")["products"] == "library"
        assert fast._products is not None
        speed_up(model, "cpu", "torch", "fast")
        assert fast._products is None
    finally:
        fast.use_library_products(False)
        fast.use_fused_batchnorm(False)


@needs_bindings
def test_trainer_products_auto_follows_the_probe(monkeypatch):
    """--products auto takes what library_products_faster says (the probe patched to each answer)
    and logs the probe's times; the reference layers never probe; the real probe times both."""
    from dslo_train import fast
    from dslo_train.train import speed_up
    faster, med = fast.library_products_faster(repeats=1)
    assert set(med) == {"torch", "library"} and all(v > 0 for v in med.values())
    assert isinstance(faster, bool)
    model = DSLO(TINY_CONFIG)
    try:
        for answer, want in ((True, "library"), (False, "torch")):
            monkeypatch.setattr(fast, "library_products_faster",
                                lambda answer=answer: (answer, {"torch": 1.0, "library": 2.0}))
            chosen = speed_up(model, "cpu", "torch", "fast", "auto")
            assert chosen["products"] == want
            assert chosen["products_probe_s"] == {"torch": 1.0, "library": 2.0}
            assert (fast._products is not None) == (want == "library")

        def no_probe():
            raise AssertionError("the reference layers must not probe the products")
        monkeypatch.setattr(fast, "library_products_faster", no_probe)
        chosen = speed_up(model, "cpu", "torch", "reference", "auto")
        assert chosen["products"] == "torch" and "products_probe_s" not in chosen
    finally:
        fast.use_library_products(False)
        fast.use_fused_batchnorm(False)
        fast.accelerate(model, False)


@needs_bindings
@pytest.mark.parametrize("bias", [False, True])
def test_library_products_match_float64(bias):
    """_linear and _add_linear through the library's product against float64 torch: the output,
    and the gradients of the input, the weight, the bias and the accumulated term; a weight
    larger than the kernel takes goes through torch."""
    from dslo_train import fast
    g = torch.Generator().manual_seed(int(bias))
    x = torch.randn(2, 300, 5, 10, generator=g)[..., ::2, :]   # a non-contiguous (2, 300, 3, 10)
    w = torch.randn(24, 10, generator=g)
    b = torch.randn(24, generator=g) if bias else None
    acc = torch.randn(2, 300, 3, 24, generator=g)
    dy = torch.randn(2, 300, 3, 24, generator=g)
    previous = fast.use_library_products(True)
    try:
        for how in ("linear", "add"):
            xi, wi, ai = (t.clone().requires_grad_() for t in (x, w, acc))
            bi = None if b is None else b.clone().requires_grad_()
            assert fast._library_applies(xi, wi)
            y = fast._linear(xi, wi, bi) if how == "linear" else fast._add_linear(ai, xi, wi)
            (y * dy).sum().backward()
            xd, wd, ad = (t.double().requires_grad_() for t in (x, w, acc))
            bd = None if b is None or how == "add" else b.double().requires_grad_()
            yd = torch.nn.functional.linear(xd, wd, bd) + (ad if how == "add" else 0)
            (yd * dy.double()).sum().backward()
            torch.testing.assert_close(y.double(), yd, rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(xi.grad.double(), xd.grad, rtol=1e-5, atol=1e-4)
            torch.testing.assert_close(wi.grad.double(), wd.grad, rtol=1e-5, atol=1e-3)
            if bd is not None:
                torch.testing.assert_close(bi.grad.double(), bd.grad, rtol=1e-5, atol=1e-3)
            if how == "add":
                torch.testing.assert_close(ai.grad, dy)
        big = torch.randn(256, 256, generator=g)      # 65 536 floats: over the kernel's limit
        assert not fast._library_applies(x, big)
        xs = torch.randn(7, 256, generator=g)
        torch.testing.assert_close(fast._linear(xs, big), xs @ big.t())
    finally:
        fast.use_library_products(previous)


@needs_bindings
def test_library_linear_names_a_bad_shape():
    import dslo
    x, w = torch.randn(5, 3), torch.randn(4, 3)
    with pytest.raises(ValueError, match="weight_t must be"):
        dslo.linear(x, w, w, None, torch.empty(5, 4))
    with pytest.raises(ValueError, match="y must be"):
        dslo.linear(x, w, w.t().contiguous(), None, torch.empty(5, 3))
    with pytest.raises(ValueError, match="bias must be"):
        dslo.linear(x, w, w.t().contiguous(), torch.empty(3), torch.empty(5, 4))
    with pytest.raises(ValueError, match="exceeds"):
        dslo.linear(torch.randn(2, 256), torch.randn(256, 256), torch.randn(256, 256), None,
                    torch.empty(2, 256))


@needs_bindings
def test_library_weight_gradient_matches_float64_and_names_a_bad_shape():
    """dslo.linear_weight_gradient over more rows than one of its chunks (4096), against float64,
    the same for 1 and 2 threads; a wrong shape is named."""
    import dslo
    g = torch.Generator().manual_seed(3)
    dy, x = torch.randn(5000, 24, generator=g), torch.randn(5000, 10, generator=g)
    want = dy.double().t() @ x.double()
    dws = []
    for threads in (1, 2):
        dw = torch.empty(24, 10)
        dslo.linear_weight_gradient(dy, x, dw, num_threads=threads)
        dws.append(dw)
    torch.testing.assert_close(dws[0].double(), want, rtol=1e-5, atol=1e-3)
    assert torch.equal(dws[0], dws[1])
    with pytest.raises(ValueError, match="dy must be"):
        dslo.linear_weight_gradient(torch.randn(4, 24), x, torch.empty(24, 10))
    with pytest.raises(ValueError, match="dw must be"):
        dslo.linear_weight_gradient(dy, x, torch.empty(10, 24))


@needs_bindings
def test_fused_batchnorm_relu_matches_float64_and_updates_running_stats():
    import copy
    import torch.nn.functional as F
    from dslo_train import fast
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3000, 32, generator=g) * 2.0 + 5.0
    dy = torch.randn(3000, 32, generator=g)
    bn = torch.nn.BatchNorm1d(32)
    with torch.no_grad():
        bn.weight.uniform_(0.5, 1.5, generator=g)
        bn.bias.uniform_(-0.5, 0.5, generator=g)
    ref_bn = copy.deepcopy(bn).double()
    previous = fast.use_fused_batchnorm(True)
    try:
        xf = x.clone().requires_grad_()
        assert fast._fused_applies(bn, xf)
        y = fast._fused_bn_relu(bn, xf)
        y.backward(dy)
    finally:
        fast.use_fused_batchnorm(previous)
    xd = x.double().requires_grad_()
    yd = F.relu(ref_bn(xd))
    yd.backward(dy.double())
    torch.testing.assert_close(y.double(), yd, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(xf.grad.double(), xd.grad, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(bn.weight.grad.double(), ref_bn.weight.grad, rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(bn.bias.grad.double(), ref_bn.bias.grad, rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(bn.running_mean.double(), ref_bn.running_mean, rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(bn.running_var.double(), ref_bn.running_var, rtol=1e-6, atol=1e-6)
    assert int(bn.num_batches_tracked) == int(ref_bn.num_batches_tracked) == 1


@needs_bindings
@pytest.mark.parametrize("library_products", [False, True])
def test_fast_layers_with_fused_batchnorm_train_like_the_reference(library_products):
    """float32 with the fused kernels (and the library's products) against the float64 reference:
    the loss and the gradients agree to float32 BatchNorm's rounding (the float32 reference
    itself is as far)."""
    from dslo_train import fast
    torch.manual_seed(3)
    ref = DSLO(TINY_CONFIG).double()
    model = DSLO(TINY_CONFIG)
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ref.state_dict().items()})
    batch = _batch(5)
    ref_loss, ref_grads = _loss_and_grads(ref, PoseLoss().double(), tuple(t.double() for t in batch), seed=11)
    accelerate(model)
    previous = fast.use_fused_batchnorm(True)
    previous_products = fast.use_library_products(library_products)
    try:
        loss, grads = _loss_and_grads(model, PoseLoss(), batch, seed=11)
    finally:
        fast.use_fused_batchnorm(previous)
        fast.use_library_products(previous_products)
    assert abs(loss.item() - ref_loss.item()) <= 1e-4 * (1 + abs(ref_loss.item()))
    worst = max(((grads[n].double() - g).abs().max() / (g.abs().max() + 1e-6)).item() for n, g in ref_grads.items())
    print(f"worst relative gradient difference {worst:.2e}")
    assert worst < 2e-2, worst


def test_warm_start_reproduces_the_folded_model(tmp_path):
    """A trainable model unfolded from a weights file gives the folded model's poses in eval mode
    on any input (BatchNorm calibrated on one batch), and trains from there."""
    from dslo_ref.weights import fold_batchnorm, load_folded_model, write_weights
    from dslo_train.warm_start import unfold_into
    torch.manual_seed(1)
    source = DSLO(TINY_CONFIG)
    for m in source.modules():           # non-trivial BatchNorm statistics before folding
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    path = tmp_path / "w.safetensors"
    write_weights(str(path), fold_batchnorm(source), TINY_CONFIG, "test")
    model = DSLO(TINY_CONFIG)
    net = ChainForward(model, PoseLoss(), chain=3)
    calib = _batch(5)
    net.eval()
    assert unfold_into(model, str(path), lambda: net(*calib))["layers"] == sum(
        isinstance(m, torch.nn.BatchNorm1d) for m in model.modules())
    folded = ChainForward(load_folded_model(str(path)), PoseLoss(), chain=3).eval()
    other = _batch(9)
    with torch.no_grad():
        _, _, got = net(*other)
        _, _, want = folded(*other)
    for (q, t), (q0, t0) in zip(got, want):
        torch.testing.assert_close(t, t0, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(q, q0, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="config"):
        unfold_into(DSLO(dict(TINY_CONFIG, relay_k=3)), str(path), lambda: None)


@needs_bindings
def test_fused_batchnorm_kernels_name_a_bad_shape():
    import dslo
    x, c = torch.randn(5, 3), torch.empty(3)
    with pytest.raises(ValueError, match="weight must be"):
        dslo.batchnorm_relu_forward(x, torch.tensor(1.0), c, 1e-5, torch.empty(5, 3), c, c, c)
    with pytest.raises(ValueError, match="y must be"):
        dslo.batchnorm_relu_forward(x, c, c, 1e-5, torch.empty(5, 2), c, c, c)
    with pytest.raises(ValueError, match="dx must be"):
        dslo.batchnorm_relu_backward(x, x, c, c, c, c, torch.empty(4, 3), c, c)


@needs_bindings
@pytest.mark.parametrize("k", [1, 6, 32])
def test_fused_max_is_the_fused_batchnorm_then_torch_max(k):
    """The last layer fused with the max over k (_bn_relu_max) against the fused BatchNorm + ReLU
    followed by torch's max: the same values and running statistics to the bit (one rounding
    formula, the first row of a maximum both ways, ties included), the same gradients to float32
    sums' order; and against torch's own BatchNorm + ReLU + max to float32 BatchNorm's rounding."""
    from dslo_ref.layers import MLPLayer
    from dslo_train import fast
    g = torch.Generator().manual_seed(k)
    x = torch.randn(3, 50, k, 24, generator=g) * 2 + 1
    if k > 2:
        x[:, ::4, 2] = x[:, ::4, 1]          # exact ties: the first row must take the gradient
    dout = torch.randn(3, 50, 24, generator=g)
    previous = fast.use_fused_batchnorm(True)
    try:
        results = []
        for how in ("fused max", "fused then max", "torch"):
            torch.manual_seed(0)
            layer = MLPLayer(24, 24, folded=False)
            with torch.no_grad():
                layer.bn.weight.uniform_(-1.0, 1.5)   # negative scales too
                layer.bn.bias.uniform_(-0.5, 0.5)
            xi = x.clone().requires_grad_(True)
            if how == "fused max":
                y = fast._bn_relu_max(layer, xi)
            elif how == "fused then max":
                y = fast._bn_relu(layer, xi).max(dim=2).values
            else:
                fast.use_fused_batchnorm(False)
                y = fast._bn_relu(layer, xi).max(dim=2).values
                fast.use_fused_batchnorm(True)
            (y * dout).sum().backward()
            results.append((y.detach(), xi.grad, layer.bn.weight.grad, layer.bn.bias.grad,
                            layer.bn.running_mean.clone(), layer.bn.running_var.clone()))
    finally:
        fast.use_fused_batchnorm(previous)
    (y0, dx0, dw0, db0, rm0, rv0), (y1, dx1, dw1, db1, rm1, rv1), (y2, dx2, dw2, db2, _, _) = results
    assert torch.equal(y0, y1) and torch.equal(rm0, rm1) and torch.equal(rv0, rv1)
    assert (y0 > 0).any() and (y0 == 0).any()
    for a, b in ((dx0, dx1), (dw0, dw1), (db0, db1)):
        assert (a - b).abs().max() <= 1e-5 * (1 + b.abs().max()), (a - b).abs().max()
    assert (y0 - y2).abs().max() <= 1e-4 * (1 + y2.abs().max())
    for a, b in ((dx0, dx2), (dw0, dw2), (db0, db2)):
        assert (a - b).abs().max() <= 1e-3 * (1 + b.abs().max()), (a - b).abs().max()
