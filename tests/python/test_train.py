"""Tests of the trainer (dslo_train): ground truth of the triplets under augmentation, the
quaternion convention, the lr schedule, and a real run (torchrun, gloo, one CPU process) that
checkpoints, resumes and exports."""
from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))

from dslo_train.data import (Augmentation, CachedSequence, ChainDataset, build_cache, chain_pairs,  # noqa: E402
                             matrix_to_quat_wxyz)
from dslo_train.train import lr_at_epoch, named_config, resume_batch, rotation_error_vector  # noqa: E402
from dslo_ref.geometry import quat_mul, quat_to_matrix  # noqa: E402

TINY_CONFIG = {
    "num_points": 128, "sample_seed": 0,
    "preprocess": {"ground_y_max": 1.1, "crop_abs_x": 30.0, "crop_abs_z": 30.0},
    "levels": [{"points": 64, "k": 8, "grouping": "knn", "radius": 0.0},
               {"points": 32, "k": 8, "grouping": "knn", "radius": 0.0},
               {"points": 16, "k": 8, "grouping": "knn", "radius": 0.0},
               {"points": 8, "k": 8, "grouping": "knn", "radius": 0.0}],
    "coarse_cv": {"k_query": 8, "k_self": 4}, "refine_cv": {"k_query": 4, "k_self": 4},
    "coarse_sa_k": 8, "upconv_k": 4, "relay_k": 4,
}


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class RigidSequence:
    """Frames that all see one fixed world cloud from camera poses P_k: frame k = P_k^-1 * world,
    point i of every frame being the same world point (the CachedSequence interface)."""

    def __init__(self, n_frames=6, n_points=64, seed=0):
        rng = np.random.default_rng(seed)
        self.world = rng.uniform(-20, 20, (n_points, 3))
        self.poses = np.tile(np.eye(4), (n_frames, 1, 1))
        for k in range(1, n_frames):
            step = np.eye(4)
            step[:3, :3] = random_rotation(rng) if k % 2 else np.eye(3)
            step[:3, 3] = rng.normal(0, 1.0, 3)
            self.poses[k] = self.poses[k - 1] @ step
        self.name, self.num_points, self.frames = "rigid", n_points, np.arange(n_frames)

    def __len__(self):
        return len(self.poses)

    def frame_points(self, k, m):
        inv = np.linalg.inv(self.poses[k])
        return (self.world @ inv[:3, :3].T + inv[:3, 3])[:m].astype(np.float32)

    def consecutive(self, k, span):
        return k + span < len(self)


@pytest.mark.parametrize("augment", [None, Augmentation(), Augmentation(mirror=1.0)])
@pytest.mark.parametrize("chain", [2, 4])
def test_chain_ground_truth_maps_source_onto_reference(augment, chain):
    ds = ChainDataset([RigidSequence()], 64, augment, seed=5, chain=chain)
    assert len(ds) == 6 - chain
    for item in range(len(ds)):
        s = ds[item]
        pts = s["points"].double()
        assert pts.shape[0] == chain + 1 and s["q_gt"].shape == (chain + 1, 4)
        for j, (r, c) in enumerate(ds.pairs):
            R = quat_to_matrix(s["q_gt"][j].double().unsqueeze(0))[0]
            assert s["q_gt"][j, 0] >= 0
            mapped = pts[c] @ R.T + s["t_gt"][j].double()
            torch.testing.assert_close(mapped, pts[r], atol=2e-4, rtol=0)


def test_augmentation_moves_the_sources_only():
    plain = ChainDataset([RigidSequence()], 64, None, chain=3)[1]
    aug = ChainDataset([RigidSequence()], 64, Augmentation(), seed=1, chain=3)[1]
    torch.testing.assert_close(aug["points"][0], plain["points"][0])
    for j in (1, 2, 3):
        assert (aug["points"][j] - plain["points"][j]).abs().max() > 1e-3


def test_mirror_reflects_whole_samples_and_leaves_the_others_as_drawn_before():
    """mirror = 0.5: a sample is either exactly the unmirrored draw, or that draw with x -> -x in
    every frame (the first too); both occur; the ground truth follows (the test above)."""
    plain = ChainDataset([RigidSequence(n_frames=12)], 64, Augmentation(), seed=4, chain=3)
    mirrored = ChainDataset([RigidSequence(n_frames=12)], 64, Augmentation(mirror=0.5), seed=4, chain=3)
    flip = torch.tensor([-1.0, 1.0, 1.0])
    kinds = set()
    for item in range(len(plain)):
        a, b = plain[item], mirrored[item]
        if torch.equal(a["points"], b["points"]):
            torch.testing.assert_close(a["t_gt"], b["t_gt"])
            kinds.add("plain")
        else:
            torch.testing.assert_close(b["points"], a["points"] * flip, atol=1e-5, rtol=0)
            torch.testing.assert_close(b["t_gt"], a["t_gt"] * flip, atol=1e-5, rtol=0)
            # R -> M R M: the quaternion's x stays, its y and z (yaw and roll) change sign.
            torch.testing.assert_close(b["q_gt"], a["q_gt"] * torch.tensor([1.0, 1.0, -1.0, -1.0]),
                                       atol=1e-5, rtol=0)
            kinds.add("mirrored")
    assert kinds == {"plain", "mirrored"}


def test_rotation_error_vector_is_the_axis_angle_of_the_error_rotation():
    """q = q_gt * q_E with E a known rotation (axis n, angle theta): the error vector is theta n,
    the same for -q, and zero for q = q_gt."""
    g = torch.Generator().manual_seed(0)
    q_gt = torch.nn.functional.normalize(torch.randn(64, 4, generator=g, dtype=torch.float64), dim=-1)
    axis = torch.nn.functional.normalize(torch.randn(64, 3, generator=g, dtype=torch.float64), dim=-1)
    theta = torch.linspace(1e-6, 3.0, 64, dtype=torch.float64).unsqueeze(-1)
    q_e = torch.cat([torch.cos(theta / 2), torch.sin(theta / 2) * axis], dim=-1)
    q = quat_mul(q_gt, q_e)
    want = torch.rad2deg(theta * axis)
    torch.testing.assert_close(rotation_error_vector(q, q_gt), want, atol=1e-9, rtol=1e-9)
    torch.testing.assert_close(rotation_error_vector(-q, q_gt), want, atol=1e-9, rtol=1e-9)
    assert rotation_error_vector(q_gt, q_gt).abs().max() < 1e-12


def test_chain_pairs_are_the_notes_triplet_at_two_and_reject_shorter():
    assert chain_pairs(2) == ((0, 1), (1, 2), (0, 2))
    assert chain_pairs(4) == ((0, 1), (1, 2), (2, 3), (3, 4), (0, 2))
    with pytest.raises(ValueError, match="at least 2"):
        chain_pairs(1)


def test_a_longer_chain_draws_the_triplets_augmentation_first():
    """The first three frames of a chain-4 sample are moved exactly as the chain-2 sample's,
    so a chain only adds frames to what the three-frame sampler of docs/network.md drew."""
    tri = ChainDataset([RigidSequence()], 64, Augmentation(), seed=2, chain=2)[1]
    four = ChainDataset([RigidSequence()], 64, Augmentation(), seed=2, chain=4)[1]
    torch.testing.assert_close(four["points"][:3], tri["points"])


def test_quaternion_of_matrix_roundtrip_and_sign():
    rng = np.random.default_rng(3)
    for _ in range(50):
        R = random_rotation(rng)
        q = matrix_to_quat_wxyz(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        back = quat_to_matrix(torch.tensor(q).unsqueeze(0))[0].numpy()
        np.testing.assert_allclose(back, R, atol=1e-9)
    # A rotation by pi about y (w = 0) and the identity.
    np.testing.assert_allclose(matrix_to_quat_wxyz(np.eye(3)), [1, 0, 0, 0])
    np.testing.assert_allclose(np.abs(matrix_to_quat_wxyz(np.diag([-1.0, 1.0, -1.0]))), [0, 0, 1, 0], atol=1e-12)


def test_lr_schedule_of_the_note():
    f = lambda e: lr_at_epoch(e, 1e-3, 0.7, 26, 1e-5)
    assert f(0) == 1e-3 and f(25) == 1e-3
    assert f(26) == pytest.approx(7e-4) and f(52) == pytest.approx(4.9e-4)
    assert f(10_000) == 1e-5


def test_resume_position_is_counted_in_samples_across_world_sizes():
    logged = []
    # 1 process x batch 4 did 10 batches (40 samples); 2 processes x batch 4 go on at their batch 5.
    assert resume_batch({"batch_in_epoch": 10, "samples_in_epoch": 40}, 4, 2, logged.append) == 5
    assert resume_batch({"batch_in_epoch": 10, "samples_in_epoch": 40}, 4, 1, logged.append) == 10
    assert not logged
    # Not a multiple of the new global batch: rounded down, and said so.
    assert resume_batch({"batch_in_epoch": 3, "samples_in_epoch": 12}, 4, 2, logged.append) == 1
    assert logged and logged[0]["event"] == "warning"
    # A checkpoint from before samples_in_epoch existed resumes by its batch count.
    assert resume_batch({"batch_in_epoch": 7}, 4, 2, logged.append) == 7


def test_sim2048_config_is_valid():
    cfg = named_config("sim2048")
    assert cfg["num_points"] == 2048 and [lv["points"] for lv in cfg["levels"]] == [512, 256, 64, 32]


def test_cache_roundtrip_and_prefix_sampling(tmp_path):
    """A cache of N points serves any M < N: its first M are the M-point sample."""
    from dslo_ref.preprocess import preprocess
    rng = np.random.default_rng(0)
    Tr = np.eye(4)
    scans = [(i, np.concatenate([rng.uniform(-20, 20, (3000, 3)), np.zeros((3000, 1))], 1).astype(np.float32))
             for i in range(4)]
    cfg = dict(TINY_CONFIG, num_points=512)
    build_cache(iter(scans), 4, Tr, np.tile(np.eye(4), (4, 1, 1)), cfg, tmp_path / "00")
    seq = CachedSequence(tmp_path / "00")
    assert len(seq) == 4 and seq.num_points == 512 and seq.consecutive(0, 2) and not seq.consecutive(2, 2)
    small = dict(cfg, num_points=100)
    for i, scan in scans:
        np.testing.assert_array_equal(seq.frame_points(i, 100), preprocess(scan, Tr[:3], small, i)[0])


def _tiny_cache(root: Path):
    """Two sequences of a rigid world seen from moving poses, cached at 128 points."""
    for name, seed in (("00", 1), ("07", 2)):
        seq = RigidSequence(n_frames=8, n_points=400, seed=seed)
        scans = [(k, np.concatenate([seq.frame_points(k, 400), np.zeros((400, 1), np.float32)], 1)) for k in range(8)]
        build_cache(iter(scans), 8, np.eye(4), seq.poses, TINY_CONFIG, root / name)


def _free_port() -> int:
    import socket
    with socket.socket() as s:   # a port nobody else's test run is using
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(args, env):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=1", f"--master_port={_free_port()}",
           "-m", "dslo_train"] + args
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)


def _tiny_torchrun_setup(tmp_path: Path, val_batches: int) -> tuple:
    """The tiny cache and config in tmp_path -> (run folder, environment, common trainer args)."""
    cache, run = tmp_path / "cache", tmp_path / "run"
    _tiny_cache(cache)
    (tmp_path / "tiny.json").write_text(json.dumps(TINY_CONFIG))
    env = dict(os.environ, PYTHONPATH=str(ROOT / "python"), OMP_NUM_THREADS="1")
    common = ["--cache", str(cache), "--train-seqs", "00", "--val-seqs", "07", "--out", str(run),
              "--config", str(tmp_path / "tiny.json"), "--batch-size", "2", "--backend", "gloo",
              "--device", "cpu", "--val-batches", str(val_batches)]
    return run, env, common


def test_torchrun_gloo_trains_checkpoints_resumes_and_exports(tmp_path):
    run, env, common = _tiny_torchrun_setup(tmp_path, val_batches=2)
    r = _torchrun(common + ["--max-steps", "2"], env)
    assert r.returncode == 0, r.stderr[-3000:]
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    start = recs[0]
    assert start["event"] == "start" and start["world_size"] == 1 and start["train_samples"] == 6
    final = recs[-1]
    assert final["event"] == "checkpoint" and final["step"] == 2 and np.isfinite(final["val_t_err_m"])
    assert (run / "last.pt").exists() and (run / "best.pt").exists()
    w_before = torch.load(run / "last.pt", weights_only=False)["model"]["head.l0.translation.weight"].clone()

    r = _torchrun(common + ["--max-steps", "4", "--resume"], env)
    assert r.returncode == 0, r.stderr[-3000:]
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert any(rec["event"] == "resume" and rec["step"] == 2 for rec in recs)
    ckpt = torch.load(run / "last.pt", weights_only=False)
    assert ckpt["trainer"]["step"] == 4 and ckpt["trainer"]["samples"] == 8
    # Each epoch is 3 batches of 2: step 4 is the first batch of epoch 1.
    assert ckpt["trainer"]["epoch"] == 1 and ckpt["trainer"]["batch_in_epoch"] == 1
    assert ckpt["trainer"]["samples_in_epoch"] == 2
    assert not torch.equal(ckpt["model"]["head.l0.translation.weight"], w_before)

    # Continuing with a longer chain is another set of samples: the epoch restarts there.
    r = _torchrun(common + ["--max-steps", "5", "--resume", "--chain", "3"], env)
    assert r.returncode == 0, r.stderr[-3000:]
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert any(rec["event"] == "warning" and "chain 2 -> 3" in rec["message"] for rec in recs)
    assert [rec for rec in recs if rec["event"] == "start"][-1]["train_samples"] == 5
    trainer = torch.load(run / "last.pt", weights_only=False)["trainer"]
    assert trainer["chain"] == 3 and trainer["step"] == 5 and trainer["epoch"] == 1
    assert trainer["samples_in_epoch"] == 2

    out = tmp_path / "w.safetensors"
    r = subprocess.run([sys.executable, "-m", "dslo_ref.export", str(run / "best.pt"), str(out)],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    from dslo_ref.weights import read_weights
    tensors, cfg, _meta = read_weights(str(out))
    assert cfg == TINY_CONFIG
    assert "head.l0.translation.weight" in tensors


def test_torchrun_without_the_relay_trains_and_keeps_the_relays_weights(tmp_path):
    """--no-temporal under torchrun: the relay never runs, so its parameters get no gradient;
    DistributedDataParallel stopped at the second step ("Expected to have finished reduction in
    the prior iteration") until the trainer froze them. They stay as they started."""
    run, env, common = _tiny_torchrun_setup(tmp_path, val_batches=1)
    common += ["--chain", "3", "--no-temporal"]
    r = _torchrun(common + ["--max-steps", "2"], env)
    assert r.returncode == 0, r.stderr[-3000:]
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert any(rec["event"] == "frozen" and rec["parameters"] > 0 for rec in recs)
    first = torch.load(run / "last.pt", weights_only=False)["model"]
    r = _torchrun(common + ["--max-steps", "3", "--resume"], env)
    assert r.returncode == 0, r.stderr[-3000:]
    later = torch.load(run / "last.pt", weights_only=False)["model"]
    relay = [k for k in first if k.startswith("relay.") and first[k].is_floating_point()]
    assert relay and all(torch.equal(first[k], later[k]) for k in relay)
    assert not torch.equal(first["head.l0.translation.weight"], later["head.l0.translation.weight"])


def _tiny_chain_inputs():
    """A tiny untrained model and a batch of two random 4-frame chains (identity ground truth)."""
    from dslo_ref.model import DSLO
    torch.manual_seed(0)
    model = DSLO(TINY_CONFIG).eval()
    g = torch.Generator().manual_seed(4)
    pts = torch.randn(2, 4, TINY_CONFIG["num_points"], 3, generator=g) * 10
    q = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(2, 4, 4).clone()
    return model, pts, q, torch.zeros(2, 4, 3)


def test_chain_forward_runs_its_pairs_as_a_stream():
    """ChainForward's consecutive pairs are exactly the stream's: the first a first pair, each
    later one from the previous pose and relayed state; the skip pair last, as a first pair.
    Truncating the gradient (bptt) changes no value."""
    from dslo_ref.loss import PoseLoss
    from dslo_train.train import ChainForward
    model, pts, q, t = _tiny_chain_inputs()
    with torch.no_grad():
        _, losses, poses = ChainForward(model, PoseLoss(), chain=3)(pts, q, t)
        _, losses_cut, poses_cut = ChainForward(model, PoseLoss(), chain=3, bptt=1)(pts, q, t)
        pyr = [model.build_pyramid(pts[:, j]) for j in range(4)]
        out = model.forward_pair(pyr[1], pyr[0])
        want = [out.pose]
        for j in (1, 2):
            out = model.forward_pair(pyr[j + 1], pyr[j], init=out.pose, state=out.state)
            want.append(out.pose)
        want.append(model.forward_pair(pyr[2], pyr[0]).pose)
    assert losses.shape == (4,)
    torch.testing.assert_close(losses_cut, losses)
    for got, got_cut, ref in zip(poses, poses_cut, want):
        for a, b, c in zip(got, got_cut, ref):
            torch.testing.assert_close(a, c)
            torch.testing.assert_close(b, c)


def test_chain_forward_without_the_relay_runs_the_engines_default_stream():
    """temporal=False (--no-temporal): every later pair starts from the previous pose with a zero
    state, as the engine's default stream runs it (OdometryOptions::temporal off), and differs
    from the relayed chain."""
    from dslo_ref.loss import PoseLoss
    from dslo_train.train import ChainForward
    model, pts, q, t = _tiny_chain_inputs()
    with torch.no_grad():
        _, _, poses = ChainForward(model, PoseLoss(), chain=3, temporal=False)(pts, q, t)
        _, _, relayed = ChainForward(model, PoseLoss(), chain=3)(pts, q, t)
        pyr = [model.build_pyramid(pts[:, j]) for j in range(4)]
        out = model.forward_pair(pyr[1], pyr[0])
        want = [out.pose]
        for j in (1, 2):
            out = model.forward_pair(pyr[j + 1], pyr[j], init=out.pose, state=None)
            want.append(out.pose)
    for got, ref in zip(poses[:3], want):
        for a, c in zip(got, ref):
            torch.testing.assert_close(a, c)
    assert not torch.equal(poses[2][1], relayed[2][1])   # the relayed state changed the third pair


def _live_tensor_bytes() -> int:
    import gc
    gc.collect()
    total = 0
    for o in gc.get_objects():
        try:
            if torch.is_tensor(o):
                total += o.numel() * o.element_size()
        except Exception:   # objects that fail isinstance probes
            pass
    return total


def _train_steps(net, opt, steps: int, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        pts = torch.randn(2, 3, TINY_CONFIG["num_points"], 3, generator=g) * 10
        q = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(2, 3, 4).clone()
        loss, _, _ = net(pts, q, torch.zeros(2, 3, 3))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()


def test_training_steps_do_not_accumulate_memory():
    """Nothing may survive a step: the live tensor bytes after 6 steps equal those after 2
    (a retained autograd graph, e.g. of the kNN distances, grows them every step)."""
    from dslo_ref.loss import PoseLoss
    from dslo_ref.model import DSLO
    from dslo_train.train import ChainForward
    torch.manual_seed(0)
    net = ChainForward(DSLO(TINY_CONFIG), PoseLoss())
    opt = torch.optim.Adam(net.parameters())
    _train_steps(net, opt, 2, seed=1)
    before = _live_tensor_bytes()
    _train_steps(net, opt, 4, seed=2)
    assert _live_tensor_bytes() - before < 4096


def test_relay_drift_table_from_a_checkpoint(tmp_path, capsys):
    """The relay-drift tool reads a trainer checkpoint and prints a row per bin of pair indices;
    the first pair has no state to relay, so it scores the same with temporal on and off."""
    from dslo_ref.model import DSLO
    from dslo_train import relay_drift
    _tiny_cache(tmp_path / "cache")
    torch.manual_seed(0)
    model = DSLO(TINY_CONFIG)
    torch.save({"model": model.state_dict(), "config": TINY_CONFIG}, tmp_path / "m.pt")
    assert relay_drift.main([str(tmp_path / "m.pt"), "--cache", str(tmp_path / "cache"), "--seq", "07"]) == 0
    rows = [line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines()[2:]]
    assert [r[0].strip() for r in rows] == ["1", "2", "3-7"]
    assert [int(r[1]) for r in rows] == [1, 1, 5]
    first = [float(x) for x in rows[0][2:]]
    assert first[0] == first[4] and first[1] == first[5]


def test_a_run_starts_from_a_weights_file(tmp_path):
    """--init-weights: a new run starts from a folded weights file (BatchNorm calibrated), logs it,
    and logs which fast paths it runs; a resumed run ignores it."""
    from dslo_ref.model import DSLO
    from dslo_ref.weights import fold_batchnorm, write_weights
    from dslo_train.train import main
    torch.manual_seed(4)
    weights = tmp_path / "w.safetensors"
    write_weights(str(weights), fold_batchnorm(DSLO(TINY_CONFIG)), TINY_CONFIG, "test")
    args, run = _tiny_run(tmp_path, "--init-weights", str(weights))
    with _fast_paths_reset():
        assert main(args + ["--max-steps", "1"]) == 0
        assert main(args + ["--max-steps", "2", "--resume", "--keep-checkpoints"]) == 0
    # --keep-checkpoints kept the second run's checkpoint beside last.pt (the first run did not)
    assert sorted(p.name for p in run.glob("step_*.pt")) == ["step_000002.pt"]
    assert torch.load(run / "step_000002.pt", weights_only=False)["trainer"]["step"] == 2
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    inits = [r for r in recs if r["event"] == "init_weights"]
    assert len(inits) == 1 and inits[0]["batchnorm_layers_calibrated"] == 90
    start = [r for r in recs if r["event"] == "start"][0]
    assert start["layers"] == "fast" and start["selection"] in ("native", "torch")
    assert torch.load(run / "last.pt", weights_only=False)["trainer"]["step"] == 2
    # The loss's weights started at their equilibrium for the loaded network, not at (0, -2.5).
    eq = [r for r in recs if r["event"] == "loss_weights"]
    assert len(eq) == 1 and eq[0]["from"] == "equilibrium"
    first = torch.load(run / "step_000002.pt", weights_only=False)["loss"]
    assert abs(float(first["s_t"]) - eq[0]["s_t"]) < 0.01 and abs(float(first["s_q"]) - eq[0]["s_q"]) < 0.01
    assert abs(eq[0]["s_t"]) > 0.1 and abs(eq[0]["s_q"] + 2.5) > 0.1


def test_a_run_from_a_weights_file_can_keep_the_initial_loss_weights(tmp_path):
    """--loss-weights initial: s_t, s_q start at PoseLoss's (0, -2.5), as for random weights."""
    from dslo_ref.model import DSLO
    from dslo_ref.weights import fold_batchnorm, write_weights
    from dslo_train.train import main
    torch.manual_seed(4)
    weights = tmp_path / "w.safetensors"
    write_weights(str(weights), fold_batchnorm(DSLO(TINY_CONFIG)), TINY_CONFIG, "test")
    args, run = _tiny_run(tmp_path, "--init-weights", str(weights), "--loss-weights", "initial",
                          "--lr", "1e-5")
    with _fast_paths_reset():
        assert main(args + ["--max-steps", "1"]) == 0
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert not [r for r in recs if r["event"] == "loss_weights"]
    loss = torch.load(run / "last.pt", weights_only=False)["loss"]
    # (one Adam step at lr 1e-5 moves a parameter by at most ~1e-5)
    assert abs(float(loss["s_t"])) < 1e-4 and abs(float(loss["s_q"]) + 2.5) < 1e-4


def test_the_warmup_ramps_the_learning_rate_over_the_first_steps(tmp_path):
    """--warmup-steps N: the logged lr of steps 1..N is lr * step / N, then lr; 0 leaves it."""
    from dslo_train.train import main, warmup_factor
    assert [warmup_factor(s, 4) for s in range(6)] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    assert warmup_factor(0, 0) == 1.0
    args, run = _tiny_run(tmp_path, "--lr", "1e-3", "--warmup-steps", "4", "--log-every", "1")
    with _fast_paths_reset():
        assert main(args + ["--max-steps", "2"]) == 0
        assert main(args + ["--max-steps", "5", "--resume"]) == 0   # the ramp goes on after a resume
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    lrs = {r["step"]: r["lr"] for r in recs if r["event"] == "step"}
    assert [round(lrs[s], 12) for s in range(1, 6)] == [2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3]


def test_the_chain_rotation_error_adds_a_bias_up_over_the_chain():
    """chain_loss: an exact chain has no error; a constant error rotation d on each of K pairs sums
    to K vec(d) (first order: d is small), whatever the pairs' own rotations and signs."""
    from dslo_ref.geometry import quat_mul, quat_normalize
    from dslo_train.chain_loss import chain_rotation_error, chain_rotation_loss
    torch.manual_seed(1)
    k, b = 6, 3
    q_gt = quat_normalize(torch.randn(b, k + 1, 4, dtype=torch.float64))
    exact = [q_gt[:, j] * (-1 if j % 2 else 1) for j in range(k)]   # -q is the same rotation
    assert chain_rotation_error(exact, q_gt).abs().max().item() < 1e-12
    assert chain_rotation_loss(exact, q_gt).item() < 1e-12
    d = quat_normalize(torch.tensor([1.0, 1e-4, -2e-4, 3e-4], dtype=torch.float64)).expand(b, 4)
    biased = [quat_mul(q_gt[:, j], d) for j in range(k)]
    e = chain_rotation_error(biased, q_gt)
    assert torch.allclose(e, k * d[:, 1:], atol=1e-10)
    assert abs(chain_rotation_loss(biased, q_gt).item() - k * d[0, 1:].norm().item()) < 1e-10


def test_the_chain_rotation_weight_adds_its_term_to_the_training_loss(tmp_path):
    """ChainForward(chain_rotation_weight=W): total = the reference's pair losses + W exp(-s_q)
    chain_rotation_loss of the stream pairs' level-0 rotations; W = 0 is the pair losses alone.
    And the trainer's flag trains with it."""
    from dslo_ref.loss import PoseLoss
    from dslo_ref.model import DSLO
    from dslo_train.chain_loss import chain_rotation_loss
    from dslo_train.train import ChainForward, main
    torch.manual_seed(3)
    model, loss_fn = DSLO(TINY_CONFIG).eval(), PoseLoss()
    chain, b = 3, 2
    pts = torch.randn(b, chain + 1, TINY_CONFIG["num_points"], 3) * 5
    q = torch.nn.functional.normalize(torch.randn(b, chain + 1, 4) * 0.01 + torch.tensor([1.0, 0, 0, 0]), dim=-1)
    t = torch.randn(b, chain + 1, 3) * 0.1
    with torch.no_grad():
        plain, pairs, poses = ChainForward(model, loss_fn, chain)(pts, q, t)
        weighted, _, _ = ChainForward(model, loss_fn, chain, chain_rotation_weight=0.5)(pts, q, t)
    assert abs(plain.item() - pairs.sum().item()) < 1e-4
    extra = 0.5 * torch.exp(-loss_fn.s_q) * chain_rotation_loss([p[0] for p in poses[:chain]], q)
    assert extra.item() > 0 and abs(weighted.item() - plain.item() - extra.item()) < 1e-4
    args, run = _tiny_run(tmp_path, "--chain-rotation-weight", "1.0")
    with _fast_paths_reset():
        assert main(args + ["--max-steps", "1"]) == 0
    assert torch.load(run / "last.pt", weights_only=False)["trainer"]["step"] == 1


def test_the_equilibrium_loss_weights_are_where_the_loss_is_lowest():
    """equilibrium_loss_weights: at the s_t, s_q it sets, the loss's gradient in both is zero and
    the loss is below its value a step either way; the loss itself is PoseLoss's."""
    from dslo_ref.loss import PoseLoss
    from dslo_train.warm_start import equilibrium_loss_weights
    torch.manual_seed(0)
    b = 5
    q_gt = torch.nn.functional.normalize(torch.randn(b, 4, dtype=torch.float64), dim=-1)
    t_gt = torch.randn(b, 3, dtype=torch.float64)
    poses = {name: (torch.nn.functional.normalize(q_gt + 0.003 * torch.randn(b, 4, dtype=torch.float64), dim=-1),
                    t_gt + 0.05 * torch.randn(b, 3, dtype=torch.float64)) for name in ("l3", "l2", "l1", "l0")}
    loss_fn = PoseLoss().double()
    found = equilibrium_loss_weights(loss_fn, lambda: loss_fn(poses, q_gt, t_gt))
    assert (loss_fn.s_t.item(), loss_fn.s_q.item()) == (found["s_t"], found["s_q"])
    assert abs(found["B"] - (1.6 + 0.8 + 0.4 + 0.2)) < 1e-9
    total = loss_fn(poses, q_gt, t_gt)
    g_t, g_q = torch.autograd.grad(total, [loss_fn.s_t, loss_fn.s_q])
    assert abs(g_t.item()) < 1e-9 and abs(g_q.item()) < 1e-9
    with torch.no_grad():
        for name, delta in (("s_t", 0.1), ("s_t", -0.1), ("s_q", 0.1), ("s_q", -0.1)):
            getattr(loss_fn, name).add_(delta)
            assert loss_fn(poses, q_gt, t_gt).item() > total.item()
            getattr(loss_fn, name).sub_(delta)


def _tiny_run(tmp_path: Path, *extra: str) -> tuple:
    """A tiny cached run's trainer arguments (sequence 00 to train, 07 to validate) -> (args, run)."""
    cache, run = tmp_path / "cache", tmp_path / "run"
    _tiny_cache(cache)
    (tmp_path / "tiny.json").write_text(json.dumps(TINY_CONFIG))
    args = ["--cache", str(cache), "--train-seqs", "00", "--val-seqs", "07", "--out", str(run),
            "--config", str(tmp_path / "tiny.json"), "--batch-size", "2", "--device", "cpu",
            "--val-batches", "1", *extra]
    return args, run


@contextlib.contextmanager
def _fast_paths_reset():
    """The trainer switches dslo_ref's selection and BatchNorm to the fast paths process-wide:
    back to the reference's after the block, so later tests see the reference."""
    from dslo_ref import selection
    from dslo_train import fast
    try:
        yield
    finally:
        selection.use_native_selection(False)
        fast.use_fused_batchnorm(False)


def _corridor_sequence(root: Path, frames: int = 130) -> Path:
    """A KITTI-layout scan sequence (Tr = identity: scans in camera 0's frame) that drives 1 m a
    frame along z through a corridor of random points, long enough for the devkit's 100 m segments."""
    from dslo_sim.kitti_io import write_poses, write_velodyne_bin
    d = root / "07"
    (d / "velodyne").mkdir(parents=True)
    (d / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    (d / "times.txt").write_text("".join(f"{0.1 * i:.6f}\n" for i in range(frames)))
    rng = np.random.default_rng(3)
    world = np.stack([rng.uniform(-20, 20, 40000), rng.uniform(-4, 1, 40000), rng.uniform(-30, frames + 30, 40000)], 1)
    # 1 m a frame along z, with a small lateral sway (so that the lagged floor errs too).
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, 2, 3] = np.arange(frames, dtype=float)
    poses[:, 0, 3] = 0.5 * np.sin(np.arange(frames) / 7.0)
    write_poses(d / "poses.txt", poses)
    for k in range(frames):
        local = world - poses[k, :3, 3]
        local = local[np.abs(local[:, 2]) < 30]
        write_velodyne_bin(d / "velodyne" / f"{k:06d}.bin",
                           np.concatenate([local, np.zeros((len(local), 1))], 1).astype(np.float32))
    return root


def test_validation_by_stream_drift_chooses_best_by_drift(tmp_path):
    """--val-stream runs each checkpoint through the C++ stream on whole sequences and logs the
    drift against the floor; --best-by drift keeps the lowest; without --val-stream it is refused."""
    if os.environ.get("DSLO_REQUIRE_BINDINGS") != "1":
        pytest.importorskip("dslo", reason="the bindings are not installed (scripts/install_bindings.sh)")
    from dslo_train.train import main
    args, run = _tiny_run(tmp_path, "--max-steps", "1")
    streams = _corridor_sequence(tmp_path / "streams")
    with _fast_paths_reset():
        with pytest.raises(SystemExit, match="needs --val-stream"):
            main(args + ["--best-by", "drift"])
        with pytest.raises(SystemExit, match="no scans"):
            main(args + ["--val-stream", str(tmp_path / "nowhere")])
        with pytest.raises(SystemExit, match="no scans in .*nowhere"):   # one of two worlds missing
            main(args + ["--val-stream", f"{streams},{tmp_path / 'nowhere'}"])
        assert main(args + ["--val-stream", str(streams), "--best-by", "drift"]) == 0
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    final = [r for r in recs if r["event"] == "checkpoint"][-1]
    assert np.isfinite(final["val_drift"]) and final["val_drift"] > 0
    assert set(final["val_stream"]) == {"07"}
    seq = final["val_stream"]["07"]
    assert seq["floor_rte_pct"] >= 0 and len(seq["rotation_bias_deg"]) == 3
    assert final["best_val_drift"] == final["val_drift"]
    assert "drift" in torch.load(run / "best.pt", weights_only=False)["description"]
    # Two worlds: each sequence scored, named by its folder, the drift their mean.
    from dslo_train.stream_val import validate_stream
    other = _corridor_sequence(tmp_path / "streams2")
    both = validate_stream(run / "val_stream.safetensors", [streams / "07", other / "07"])
    assert set(both["val_stream"]) == {str(streams / "07"), str(other / "07")}
    assert both["val_drift"] == pytest.approx(np.mean([r["drift"] for r in both["val_stream"].values()]))


def test_weight_ema_is_the_moving_average_of_every_float_tensor_and_swaps_back():
    """dslo_train.ema: ema = d * ema + (1 - d) * weights after each update, for parameters and
    BatchNorm's running statistics; the integer batch counter copied; swapped_in restores."""
    from dslo_train.ema import WeightEMA
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4))
    ema = WeightEMA(net, 0.75)
    expect = {k: v.detach().clone().double() for k, v in net.state_dict().items()}
    for _ in range(3):
        with torch.no_grad():
            net[0].weight.add_(torch.randn_like(net[0].weight))
        net.train()
        net(torch.randn(8, 3))   # moves the running statistics and the batch counter
        ema.update(net)
        for k, v in net.state_dict().items():
            expect[k] = 0.75 * expect[k] + 0.25 * v.double() if torch.is_floating_point(v) else v.double()
    assert ema.steps == 3
    for k, v in ema.shadow.items():
        assert torch.allclose(v.double(), expect[k], atol=1e-6), k
    assert ema.shadow["1.num_batches_tracked"].item() == 3
    own = {k: v.clone() for k, v in net.state_dict().items()}
    with ema.swapped_in(net):
        assert torch.equal(net[0].weight, ema.shadow["0.weight"])
    for k, v in net.state_dict().items():
        assert torch.equal(v, own[k]), k
    other = WeightEMA(net, 0.5)
    other.load_state_dict(ema.state_dict())
    assert other.steps == 3 and other.decay == 0.5   # the decay is the run's argument
    assert torch.equal(other.shadow["0.weight"], ema.shadow["0.weight"])
    with pytest.raises(ValueError, match="decay"):
        WeightEMA(net, 1.0)
    with pytest.raises(ValueError, match="other tensors"):
        WeightEMA(torch.nn.Linear(3, 4), 0.5).load_state_dict(ema.state_dict())


def test_a_run_with_ema_scores_saves_and_resumes_the_average(tmp_path):
    """--ema: ema.pt (export-ready) and best.pt hold the average, not the weights; the average is
    in last.pt and a resumed run continues it; --keep-checkpoints keeps step_N.ema.pt."""
    from dslo_ref.export import export_checkpoint
    from dslo_train.train import main
    args, run = _tiny_run(tmp_path, "--ema", "0.5", "--lr", "1e-2")
    with _fast_paths_reset():
        assert main(args + ["--max-steps", "2"]) == 0
        assert main(args + ["--max-steps", "3", "--resume", "--keep-checkpoints"]) == 0
    last = torch.load(run / "last.pt", weights_only=False)
    average = torch.load(run / "ema.pt", weights_only=False)
    assert last["ema"]["steps"] == 3 and "over 3 steps" in average["description"]
    for k, v in average["model"].items():
        assert torch.equal(v, last["ema"]["shadow"][k]), k
    moved = [k for k, v in average["model"].items()
             if torch.is_floating_point(v) and not torch.equal(v, last["model"][k])]
    assert moved, "the average equals the weights: nothing was averaged"
    best = torch.load(run / "best.pt", weights_only=False)
    assert "weight average" in best["description"]
    kept = torch.load(run / "step_000003.ema.pt", weights_only=False)
    assert all(torch.equal(v, average["model"][k]) for k, v in kept["model"].items())
    export_checkpoint(str(run / "ema.pt"), str(tmp_path / "ema.safetensors"))   # export-ready
    recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    emas = [r for r in recs if r["event"] == "ema"]
    assert [(r["resumed"], r["steps_averaged"]) for r in emas] == [(False, 0), (True, 2)]


def test_the_cache_builder_keeps_a_complete_cache_of_the_same_source(tmp_path, monkeypatch):
    """python -m dslo_train.cache run again (a command cut off halfway, rerun) keeps the
    sequences already cached from the same scans and frames, and rebuilds on another frame range,
    on --force, and where the cache is incomplete."""
    from dslo_sim.kitti_io import write_velodyne_bin
    from dslo_train import cache as cache_mod
    root = tmp_path / "kitti"
    rng = np.random.default_rng(0)
    for name in ("00", "01"):
        seq_dir = root / "sequences" / name
        (seq_dir / "velodyne").mkdir(parents=True)
        (seq_dir / "calib.txt").write_text("Tr: " + " ".join(map(str, np.eye(4)[:3].reshape(-1))) + "\n")
        for k in range(3):
            scan = np.concatenate([rng.uniform(-20, 20, (3000, 3)), np.zeros((3000, 1))], 1)
            write_velodyne_bin(seq_dir / "velodyne" / f"{k:06d}.bin", scan.astype(np.float32))
        (root / "poses").mkdir(exist_ok=True)
        (root / "poses" / f"{name}.txt").write_text(
            "\n".join(" ".join(map(str, np.eye(4)[:3].reshape(-1))) for _ in range(3)) + "\n")
    built = []
    real_build = cache_mod.build_cache

    def counting(frames, n, Tr, poses, cfg, stem, log=None, meta=None):
        built.append(Path(stem).name)
        return real_build(frames, n, Tr, poses, cfg, stem, log, meta)
    monkeypatch.setattr(cache_mod, "build_cache", counting)
    out = tmp_path / "cache"
    args = [str(out), "--seqs", "00,01", "--kitti", str(root), "--num-points", "256"]
    assert cache_mod.main(args) == 0 and built == ["00", "01"]
    assert cache_mod.main(args) == 0 and built == ["00", "01"]          # both kept
    (out / "01.npy").rename(out / "01.partial.npy")                     # as if cut off in 01
    assert cache_mod.main(args) == 0 and built == ["00", "01", "01"]
    assert cache_mod.main(args + ["--frames", "0:2"]) == 0 and built[-2:] == ["00", "01"]
    assert len(CachedSequence(out / "00")) == 2
    assert cache_mod.main(args + ["--frames", "0:2", "--force"]) == 0 and len(built) == 7
    assert cache_mod.main(args + ["--frames", "0:2", "--num-points", "128"]) == 0 and len(built) == 9
