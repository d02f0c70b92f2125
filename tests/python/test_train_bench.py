"""dslo_train.bench on its smallest setting: the fields exist (no timing asserts)."""
import json

from dslo_train import bench


def test_bench_smallest_setting_reports_every_field(capsys):
    argv = ["--config", "small", "--chain", "2", "--batch", "1", "--warmup", "1", "--steps", "1",
            "--profile-steps", "1", "--data", "synthetic", "--json"]
    assert bench.main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("date", "command", "config", "chain", "batch", "threads", "data", "data_load_s_per_sample",
                "loadavg_start", "loadavg_end", "peak_rss_mb", "peak_rss_mb_after_data", "variants"):
        assert key in r, key
    assert r["chain"] == 2 and r["batch"] == 1 and r["threads"] == 1
    assert r["data"].startswith("synthetic")
    (v,) = r["variants"]
    assert v["variant"] == "baseline"
    assert v["samples_per_s"] > 0 and v["step_s_median"] > 0 and len(v["step_s"]) == 1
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
