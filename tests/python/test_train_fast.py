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
    from dslo_train.train import speed_up
    model = DSLO(TINY_CONFIG)
    try:
        chosen = speed_up(model, "cpu", selection, "fast")
        assert chosen == {"selection": selection, "layers": "fast"}
        assert (sel._native is not None) == (selection == "native")
    finally:
        sel.use_native_selection(False)
    with pytest.raises(ValueError, match="--layers"):
        speed_up(model, "cpu", "torch", "quick")
