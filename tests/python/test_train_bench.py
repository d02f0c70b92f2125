"""dslo_train.bench on its smallest setting: the fields exist (no timing asserts)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dslo_train import bench
from dslo_train.train import malloc_in_use

_TCMALLOC = Path("/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4")


def test_bench_smallest_setting_reports_every_field(capsys):
    argv = ["--config", "small", "--chain", "2", "--batch", "1", "--warmup", "1", "--steps", "1",
            "--profile-steps", "1", "--data", "synthetic", "--json"]
    assert bench.main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("date", "command", "config", "chain", "batch", "threads", "data", "data_load_s_per_sample",
                "loadavg_start", "loadavg_end", "peak_rss_mb", "peak_rss_mb_after_data", "malloc",
                "variants"):
        assert key in r, key
    assert r["chain"] == 2 and r["batch"] == 1 and r["threads"] == 1
    assert r["data"].startswith("synthetic")
    (v,) = r["variants"]
    assert v["variant"] == "baseline"
    assert v["samples_per_s"] > 0 and v["step_s_median"] > 0 and len(v["step_s"]) == 1
    assert v["sys_s_median"] >= 0 and v["minor_faults_median"] >= 0
    assert v["peak_rss_mb"] > 0 and v["loss_last"] == v["loss_last"]   # finite, not NaN
    p = v["profile"]
    assert set(p["shares"]) == set(bench.GROUPS)
    assert abs(sum(p["shares"].values()) - 1.0) < 1e-6
    assert p["groups_s_per_step"]["matrix products"] > 0
    assert p["groups_s_per_step"]["FPS"] > 0 and p["groups_s_per_step"]["kNN/topk"] > 0
    assert p["groups_s_per_step"]["optimizer"] > 0
    # the table form prints too
    assert "samples/s" in bench.format_result(r) and "peak RSS" in bench.format_result(r)


def test_group_of_names():
    assert bench.group_of("aten::mm") == "matrix products"
    assert bench.group_of("aten::native_batch_norm_backward") == "BatchNorm fwd+bwd"
    assert bench.group_of("aten::threshold_backward") == "ReLU fwd+bwd"
    assert bench.group_of("aten::topk") == "kNN/topk"
    assert bench.group_of("aten::gather") == "gather/index"
    assert bench.group_of("aten::max") == "max/reductions"
    assert bench.group_of("aten::cat") == "cat/copy"
    assert bench.group_of("Optimizer.step#Adam.step") == "optimizer"
    assert bench.group_of("_LibraryLinearBackward") == "matrix products"
    assert bench.group_of("autograd::engine::evaluate_function: _LibraryLinear") == "matrix products"
    assert bench.group_of("aten::mul") == "other"


def test_variants_are_timed_interleaved_with_paired_ratios(capsys, monkeypatch):
    """Every variant's timed steps alternate with the others' in a rotating order; the paired ratio
    of the first to itself is 1; --sequential times them one after another."""
    calls = []
    real = dict(bench.VARIANTS)

    def recording(name):
        def build(*a, **k):
            step = real[name](*a, **k)

            def wrapped(batch):
                calls.append(name)
                return step(batch)
            wrapped.label_scopes = step.label_scopes
            return wrapped
        return build
    monkeypatch.setattr(bench, "VARIANTS", {n: recording(n) for n in ("baseline", "fast")})
    argv = ["--config", "small", "--chain", "2", "--batch", "1", "--warmup", "0", "--steps", "2",
            "--profile-steps", "0", "--data", "synthetic", "--json", "--variants", "baseline,fast"]
    assert bench.main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    assert calls == ["baseline", "fast", "fast", "baseline"]
    assert r["variants"][0]["speedup_vs_first_paired"] == 1.0
    assert r["variants"][1]["cpu_speedup_vs_first_paired"] > 0
    calls.clear()
    assert bench.main(argv + ["--sequential"]) == 0
    assert calls == ["baseline", "baseline", "fast", "fast"]


def test_malloc_in_use_names_the_allocator():
    """glibc in this process (pytest preloads nothing); tcmalloc in a child that preloads it, as
    scripts/train_default_model.sh does (scripts/install_deps.sh installs the library)."""
    assert malloc_in_use() in ("glibc", "tcmalloc", "jemalloc")
    if "LD_PRELOAD" not in os.environ:
        assert malloc_in_use() == "glibc"
    if not _TCMALLOC.exists():
        pytest.skip(f"{_TCMALLOC} not installed")
    env = dict(os.environ, LD_PRELOAD=str(_TCMALLOC))
    out = subprocess.run([sys.executable, "-c", "from dslo_train.train import malloc_in_use; "
                          "print(malloc_in_use())"], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "tcmalloc"
