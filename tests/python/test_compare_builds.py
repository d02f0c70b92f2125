"""bench/compare_builds.py: builds alternated round by round, medians, minima and per-round
ratios to the first build; bad arguments refused with the reason."""
import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUILD = os.path.join(ROOT, "build")
BENCH = os.path.join(BUILD, "bench", "dslo_bench")


def _module():
    spec = importlib.util.spec_from_file_location(
        "compare_builds", os.path.join(ROOT, "bench", "compare_builds.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not os.access(BENCH, os.X_OK), reason="build/bench/dslo_bench not built")
def test_a_build_against_itself_gives_every_stage_and_ratios(capsys):
    # The small config's weights keep it quick: 2 rounds x 2 builds x 2 frames at 1 thread.
    weights = os.path.join(ROOT, "tests", "data", "golden_small_weights.safetensors")
    assert _module().main(["--rounds", "2", "--frames", "2", "--warmup", "2", "--threads", "1",
                           "--weights", weights, f"a={BUILD}", f"b={BUILD}"]) == 0
    out = capsys.readouterr().out
    run_lines = [line for line in out.splitlines() if line.startswith("round ")]
    assert len(run_lines) == 4  # 2 rounds x 2 builds, in alternation
    assert out.index("round 1 a") < out.index("round 1 b") < out.index("round 2 a")
    table = out[out.index("threads 1"):].splitlines()
    header = table[1].split()
    for column in ("total", "pyramid", "level0", "cpu"):
        assert column in header
    a_row = next(line for line in table if line.split()[0] == "a")
    ratio_row = next(line for line in table if line.split()[0] == "ratio")
    assert len(a_row.split("/")) == len(header)  # "median / min" per column
    ratios = [float(v) for v in ratio_row.split()[1:]]
    assert len(ratios) == len(header) - 1 and all(0.05 < r < 20 for r in ratios)


def test_bad_arguments_are_refused_with_the_reason(tmp_path, capsys):
    module = _module()
    with pytest.raises(SystemExit):
        module.main(["nonsense"])
    assert "expected NAME=BUILD_DIR" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        module.main([f"a={tmp_path}"])
    assert "no executable" in capsys.readouterr().err
    if os.access(BENCH, os.X_OK):
        with pytest.raises(SystemExit):
            module.main([f"a={BUILD}", f"a={BUILD}"])
        assert "names must differ" in capsys.readouterr().err
