"""The reference model: shapes, batching, initialisation, dropout, the stream's switches, loss."""
import numpy as np
import pytest
import torch

from dslo_ref.config import get_config, validate_config
from dslo_ref.export import random_model
from dslo_ref.loss import PoseLoss
from dslo_ref.model import DSLO, FEATURE_WIDTHS
from dslo_ref.odometry import ReferenceOdometry, StreamOptions
from dslo_ref.scene import KITTI_TR_00, scan


@pytest.fixture(scope="module")
def small_model():
    return random_model(5, "small")


def clouds(batch=2, n=1024, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(batch, n, 3, generator=g) * torch.tensor([40.0, 3.0, 40.0]) - 20
    return a, a + 0.05 * torch.randn(batch, n, 3, generator=g)


def test_pyramid_and_pose_shapes(small_model):
    cfg = small_model.cfg
    a, b = clouds()
    with torch.no_grad():
        pyr = small_model.build_pyramid(a)
        for l, lv in enumerate(cfg["levels"]):
            assert pyr.xyz[l].shape == (2, lv["points"], 3)
            assert pyr.features[l].shape == (2, lv["points"], FEATURE_WIDTHS[l])
            assert pyr.group_idx[l].shape == (2, lv["points"], lv["k"])
        out = small_model.forward_pair(pyr, small_model.build_pyramid(b))
    assert list(out.poses) == ["coarse", "l3", "l2", "l1", "l0"]
    for q, t in out.poses.values():
        assert q.shape == (2, 4) and t.shape == (2, 3)
        np.testing.assert_allclose(q.norm(dim=-1).numpy(), 1.0, atol=1e-6)
    c, E = out.state
    assert c.shape == E.shape == (2, cfg["levels"][3]["points"], 64)


def test_batch_equals_single_runs(small_model):
    a, b = clouds()
    with torch.no_grad():
        both = small_model(a, b)
        one = small_model(a[1:], b[1:])
    for name in both.poses:
        np.testing.assert_allclose(both.poses[name][0][1:], one.poses[name][0], atol=1e-6)
        np.testing.assert_allclose(both.poses[name][1][1:], one.poses[name][1], atol=1e-6)


def test_sequential_pair_uses_init_and_state(small_model):
    a, b = clouds(1)
    with torch.no_grad():
        pa, pb = small_model.build_pyramid(a), small_model.build_pyramid(b)
        first = small_model.forward_pair(pb, pa)
        second = small_model.forward_pair(pa, pb, init=first.pose, state=first.state)
    assert "coarse" not in second.poses


def test_untrained_net_predicts_near_identity():
    model = DSLO(get_config("small")).eval()     # PyTorch init + recommended head init
    for head in model.head.values():
        assert head.rotation.bias.tolist() == [1.0, 0.0, 0.0, 0.0]
        assert head.rotation.weight.abs().max() <= 1e-3
    a, b = clouds(1)
    with torch.no_grad():
        q, t = model(a, b).pose
    assert abs(q[0, 0].item()) > 0.999 and t.abs().max() < 0.05


def test_dropout_only_in_training(small_model):
    a, b = clouds(1)
    with torch.no_grad():
        pa, pb = small_model.build_pyramid(a), small_model.build_pyramid(b)   # eval-mode BN
        p1, p2 = small_model.forward_pair(pa, pb).pose, small_model.forward_pair(pa, pb).pose
        assert torch.equal(p1[0], p2[0])
        for head in small_model.head.values():
            head.train()                           # dropout sits in the heads only
        torch.manual_seed(0)
        t1 = small_model.forward_pair(pa, pb).pose
        torch.manual_seed(1)
        t2 = small_model.forward_pair(pa, pb).pose
        small_model.eval()
    assert not torch.equal(t1[1], t2[1])


def test_training_step_has_finite_gradients():
    model = DSLO(get_config("small")).train()
    loss_fn = PoseLoss()
    a, b = clouds(1)
    a[:, 1] = a[:, 0]                              # duplicate points: zero distances in G
    out = model(a, b)
    q_gt = torch.tensor([[1.0, 0, 0, 0]])
    t_gt = torch.tensor([[0.0, 0, 1.0]])
    loss = loss_fn(out.poses, q_gt, t_gt)
    loss.backward()
    assert torch.isfinite(loss)
    grads = [p.grad for p in list(model.parameters()) + list(loss_fn.parameters())]
    assert all(g is not None and torch.isfinite(g).all() for g in grads if g is not None)
    assert loss_fn.s_q.grad is not None and model.pyramid.l0.mlp[0].conv.weight.grad.abs().sum() > 0


def test_loss_closed_form():
    loss_fn = PoseLoss()
    q = torch.tensor([[1.0, 0, 0, 0]])
    t = torch.tensor([[0.0, 0, 0]])
    # Ground truth with w < 0 is flipped first: -(1, 0, 0, 0) is the same rotation, zero error.
    q_gt = torch.tensor([[-1.0, 0, 0, 0]])
    t_gt = torch.tensor([[1.0, -2.0, 0.5]])
    level = loss_fn.level_loss(q, t, q_gt, t_gt).item()
    assert level == pytest.approx(3.5 * 1.0 + 0.0 + 0.0 + (-2.5), abs=1e-5)
    total = loss_fn({"l3": (q, t), "l0": (q, t)}, q_gt, t_gt).item()
    assert total == pytest.approx((1.6 + 0.2) * level, abs=1e-5)


def test_config_validation():
    validate_config(get_config("full"))
    cfg = get_config("small")
    cfg["relay_k"] = 1000
    with pytest.raises(ValueError, match="relay_k"):
        validate_config(cfg)
    cfg = get_config("small")
    cfg["levels"][1]["points"] = 300        # more than level 0's 256
    with pytest.raises(ValueError, match="levels"):
        validate_config(cfg)


def run_stream(model, options, frames=3):
    stream = ReferenceOdometry(model, KITTI_TR_00, options)
    return [stream.push(scan(t)) for t in range(frames)]


def test_stream_states_and_global_pose(small_model):
    """The schedule of decision 9 and the chaining of decision 10. (The switches are checked on
    the golden runs, tests/python/test_golden.py, which regenerates them.)"""
    default = run_stream(small_model, StreamOptions())
    assert [r.status for r in default] == ["first_frame", "ok", "ok"]
    assert [r.init for r in default[1:]] == ["coarse", "sequential"]
    assert "coarse" in default[1].poses and "coarse" not in default[2].poses
    np.testing.assert_allclose(default[1].T_world_cur, default[1].T_prev_cur, atol=0)
    np.testing.assert_allclose(default[2].T_world_cur,
                               default[1].T_world_cur @ default[2].T_prev_cur, atol=1e-12)
    no_seq = run_stream(small_model, StreamOptions(sequential_init=False), frames=3)
    assert [r.init for r in no_seq[1:]] == ["coarse", "coarse"]
    with pytest.raises(ValueError, match="relay"):
        ReferenceOdometry(small_model, KITTI_TR_00, StreamOptions(relay="furthest"))


def test_stream_empty_frame_keeps_state(small_model):
    stream = ReferenceOdometry(small_model, KITTI_TR_00)
    stream.push(scan(0))
    ground_only = np.array([[5.0, 0.0, -1.73, 0.0]] * 10, dtype=np.float32)
    assert stream.push(ground_only).status == "empty_frame"
    assert stream.frame_index == 1
    assert stream.push(scan(1)).init == "coarse"


def test_ball_query_grouping_config():
    """Config alternative: ball query at level 0 (decision 4), and decision 12's own search."""
    cfg = get_config("small")
    cfg["levels"][0].update(grouping="ball", radius=2.0)
    cfg["levels"][3]["k"] = 4                      # != coarse_sa_k: the coarse SA searches itself
    model = DSLO(cfg).eval()
    a, b = clouds(1)
    with torch.no_grad():
        pa = model.build_pyramid(a)
        out = model.forward_pair(pa, model.build_pyramid(b))
    gidx, c = pa.group_idx[0][0], pa.xyz[0][0]
    d2 = ((a[0][gidx] - c[:, None]) ** 2).sum(-1)
    assert bool((d2 <= 4.0 + 1e-5).all())          # members only (short groups repeat the first)
    assert gidx[0, 0] == 0     # centroid 0 is point 0, the lowest index inside its own ball
    assert model.coarse_sa_idx(pa).shape == (1, 32, 8)
    assert torch.isfinite(out.pose[0]).all()
