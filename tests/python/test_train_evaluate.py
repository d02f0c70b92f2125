"""End to end: the evaluation on a short simulated drive (KISS-ICP through Tr, the lagged floor)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from dslo_sim import write_poses  # noqa: E402
from dslo_sim.__main__ import main as sim_main  # noqa: E402
from dslo_train.evaluate import main as eval_main  # noqa: E402
from test_sim import CALIB, REPO_CALIB_FALLBACK, straight_poses  # noqa: E402


def test_kiss_icp_and_floor_on_a_simulated_drive(tmp_path):
    calib = CALIB
    if not calib.exists():
        calib = tmp_path / "calib.txt"
        calib.write_text(REPO_CALIB_FALLBACK)
    poses_path = tmp_path / "poses.txt"
    write_poses(poses_path, straight_poses(110, step_m=1.0, yaw_rate=0.0))   # 109 m, one segment
    root = tmp_path / "sequences"
    assert sim_main([str(poses_path), str(calib), str(root / "00"), "--seed", "1"]) == 0
    rows_path = tmp_path / "rows.json"
    assert eval_main(["--root", str(root), "--seqs", "00", "--methods", "kiss_icp,lagged_gt",
                      "--out", str(tmp_path / "eval"), "--json", str(rows_path)]) == 0
    rows = {r["method"]: r for r in json.loads(rows_path.read_text())}
    # The floor misses the first frame's 1 m and then follows exactly: 1 m short over 100 m.
    assert rows["lagged_gt"]["segments"] == 1
    assert abs(rows["lagged_gt"]["rte_pct"] - 1.0) < 1e-6
    # KISS-ICP on a static, de-skewed world registers well; a wrong Tr conversion would not.
    assert rows["kiss_icp"]["rte_pct"] < 1.0 and rows["kiss_icp"]["rre_deg_per_100m"] < 1.0
    est = np.loadtxt(tmp_path / "eval" / "00" / "kiss_icp.txt")
    assert est.shape == (110, 12) and abs(est[-1, 11] - 109.0) < 1.5   # forward along camera z

    # --reuse scores the poses and timing an earlier run left instead of rerunning the method.
    again_path = tmp_path / "again.json"
    assert eval_main(["--root", str(root), "--seqs", "00", "--methods", "kiss_icp,lagged_gt",
                      "--out", str(tmp_path / "eval"), "--json", str(again_path), "--reuse", "kiss_icp"]) == 0
    again = {r["method"]: r for r in json.loads(again_path.read_text())}
    assert again["kiss_icp"]["engine"].endswith("(reused run)")
    for key in ("rte_pct", "rre_deg_per_100m", "ms_per_frame", "segments"):
        assert again["kiss_icp"][key] == rows["kiss_icp"][key]
    # A reused method whose sidecar is missing is an error, not a silent rerun.
    (tmp_path / "eval" / "00" / "kiss_icp.json").unlink()
    try:
        eval_main(["--root", str(root), "--seqs", "00", "--methods", "kiss_icp", "--out", str(tmp_path / "eval"),
                   "--reuse", "kiss_icp"])
    except SystemExit as e:
        assert "kiss_icp.json" in str(e)
    else:
        raise AssertionError("--reuse without a sidecar must fail")
    # The engine's switches are C++ methods: asked for without the engine, a clear error.
    try:
        eval_main(["--root", str(root), "--seqs", "00", "--methods", "dslo_no_temporal", "--engine", "python",
                   "--out", str(tmp_path / "eval")])
    except SystemExit as e:
        assert "C++ engine only" in str(e)
    else:
        raise AssertionError("dslo_no_temporal without the C++ engine must fail")


def test_dropped_sequences(tmp_path):
    """--drop: every2 keeps the even frames, gaps03 skips 0-3 frames after each kept one; the
    derived sequence links the same scans and carries the kept poses and timestamps."""
    from dslo_train.evaluate import dropped_sequence, kept_frames
    assert kept_frames(7, "every2") == [0, 2, 4, 6]
    keep = kept_frames(200, "gaps03")
    steps = np.diff(keep)
    assert keep[0] == 0 and set(steps) == {1, 2, 3, 4} and keep == kept_frames(200, "gaps03")
    src = tmp_path / "sequences" / "00"
    (src / "velodyne").mkdir(parents=True)
    for i in range(9):
        np.full((3, 4), i, np.float32).tofile(src / "velodyne" / f"{i:06d}.bin")
    (src / "calib.txt").write_text(REPO_CALIB_FALLBACK)
    (src / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(9)))
    poses = np.tile(np.eye(4), (9, 1, 1))
    poses[:, 2, 3] = np.arange(9.0)
    write_poses(src / "poses.txt", poses)
    dst = dropped_sequence(src, tmp_path / "sequences_every2" / "00", "every2")
    scans = sorted((dst / "velodyne").glob("*.bin"))
    assert [p.name for p in scans] == [f"{j:06d}.bin" for j in range(5)]
    assert np.fromfile(scans[2], np.float32)[0] == 4.0                 # frame 4's scan
    assert np.loadtxt(dst / "poses.txt")[:, 11].tolist() == [0, 2, 4, 6, 8]
    assert np.loadtxt(dst / "times.txt").tolist() == [0.0, 0.2, 0.4, 0.6, 0.8]


def test_reported_median_is_read_from_the_dslo_run_summary():
    # The table's ms/frame for dslo_run is the per-frame median of its own summary, not the
    # process's wall time (which includes loading the model and reading every scan).
    from dslo_train.evaluate import reported_median_ms
    log = ("model          m.safetensors\nframes         5 (4 ok, 1 first)\n"
           "latency        median 26.3 ms, p95 36.1 ms (4 frames after the first)\n"
           "refinement     4 applied\n               median 4.1 ms, p95 6.5 ms of the latency\n")
    assert reported_median_ms(log) == 26.3
    assert reported_median_ms("frames 1\n") is None
    assert reported_median_ms("latency        n/a\n") is None


def test_a_build_that_fails_the_parity_gate_stops_the_run(tmp_path):
    """The first dslo_run found is the one scored: when it fails the gate the evaluation stops,
    naming it, instead of scoring another (possibly stale) build."""
    import pytest
    seq = tmp_path / "sequences" / "07"
    (seq / "velodyne").mkdir(parents=True)
    np.zeros((10, 4), np.float32).tofile(seq / "velodyne" / "000000.bin")
    (seq / "calib.txt").write_text(REPO_CALIB_FALLBACK)
    broken = tmp_path / "dslo_run"
    broken.write_text("#!/bin/sh\necho broken >&2\nexit 3\n")
    broken.chmod(0o755)
    with pytest.raises(SystemExit, match="dslo_run disagrees with the PyTorch reference.*exit 3"):
        eval_main(["--root", str(tmp_path / "sequences"), "--seqs", "07", "--out", str(tmp_path / "eval"),
                   "--methods", "dslo", "--dslo-run", str(broken)])
