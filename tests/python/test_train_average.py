"""dslo_train.average: checkpoints' weights averaged tensor by tensor, export-ready."""
import pytest
import torch

from dslo_ref import export, weights
from dslo_train import average


def _checkpoint(path, seed, cfg="small", loss=None):
    model = export.random_model(seed, cfg)
    export.save_checkpoint(str(path), model, f"seed {seed}",
                           loss=loss if loss is not None else {"s_t": torch.tensor(float(seed)),
                                                               "s_q": torch.tensor(-2.5)})
    return model


def test_average_is_the_mean_of_every_float_tensor_and_exports(tmp_path):
    a = _checkpoint(tmp_path / "a.pt", 1)
    b = _checkpoint(tmp_path / "b.pt", 2)
    c = _checkpoint(tmp_path / "c.pt", 3)
    out = tmp_path / "avg.pt"
    assert average.main([str(out), str(tmp_path / "a.pt"), str(tmp_path / "b.pt"),
                         str(tmp_path / "c.pt")]) == 0
    ckpt = torch.load(out, map_location="cpu", weights_only=False)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert set(ckpt["model"]) == set(sa)
    floats = 0
    for name, t in ckpt["model"].items():
        if torch.is_floating_point(t):
            floats += 1
            expect = ((sa[name].double() + sb[name].double() + sc[name].double()) / 3).float()
            assert torch.equal(t, expect), name
        else:  # the batch counters: the first input's
            assert torch.equal(t, sa[name]), name
    assert floats > 100
    assert ckpt["config"] == a.cfg
    assert float(ckpt["loss"]["s_t"]) == pytest.approx(2.0)
    assert "seed 1" in ckpt["description"] and "seed 3" in ckpt["description"]
    # export-ready: the averaged model folds and writes like any checkpoint
    exported = tmp_path / "avg.safetensors"
    export.main([str(out), str(exported)])
    tensors, _, _ = weights.read_weights(str(exported))
    assert len(tensors) == len(weights.fold_batchnorm(a))


def test_average_refuses_mismatched_or_broken_inputs(tmp_path):
    _checkpoint(tmp_path / "a.pt", 1)
    _checkpoint(tmp_path / "full.pt", 2, cfg="full")
    with pytest.raises(SystemExit, match="full.pt: its config differs"):
        average.average_checkpoints([str(tmp_path / "a.pt"), str(tmp_path / "full.pt")])
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit, match="junk.pt: not a readable checkpoint"):
        average.average_checkpoints([str(tmp_path / "a.pt"), str(tmp_path / "junk.pt")])
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match="other.pt: not a trainer checkpoint"):
        average.average_checkpoints([str(tmp_path / "a.pt"), str(tmp_path / "other.pt")])
    with pytest.raises(SystemExit, match="at least two"):
        average.average_checkpoints([str(tmp_path / "a.pt")])
