"""The Python bindings (`import dslo`, bindings/python): the stream against dslo_run on a sequence
from dslo_synth (the network alone, with the refinement, the refinement from constant velocity),
the result object, when push() copies its input, the library's errors as Python exceptions, the
GIL released during a frame, and the selection kernels against python/dslo_ref/selection.py.

scripts/test.sh installs the bindings into .venv and sets DSLO_REQUIRE_BINDINGS=1, so that there
a missing module fails; elsewhere (a venv without them) these tests are skipped."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

if os.environ.get("DSLO_REQUIRE_BINDINGS") == "1":
    import dslo
else:
    dslo = pytest.importorskip("dslo", reason="the bindings are not installed (scripts/install_bindings.sh)")

from dslo_ref.selection import ball_query, farthest_point_sample, knn  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
WEIGHTS = ROOT / "models" / "dslo_default.safetensors"
FRAMES = 12


def tool(name: str) -> Path:
    """The built tool: $DSLO_TOOLS/NAME, else build/tools/NAME (scripts/build.sh)."""
    base = Path(os.environ["DSLO_TOOLS"]) if os.environ.get("DSLO_TOOLS") else ROOT / "build" / "tools"
    path = base / name
    if not path.is_file():
        if os.environ.get("DSLO_REQUIRE_BINDINGS") == "1":
            raise AssertionError(f"{path} is not built (scripts/build.sh)")
        pytest.skip(f"{path} is not built (scripts/build.sh)")
    return path


class Sequence:
    def __init__(self, root: Path):
        self.root = root
        line = next(x for x in (root / "calib.txt").read_text().splitlines() if x.startswith("Tr:"))
        self.Tr = np.array([float(v) for v in line.split()[1:]]).reshape(3, 4)
        self.times = np.loadtxt(root / "times.txt")
        self.scans = [np.fromfile(f, np.float32).reshape(-1, 4)
                      for f in sorted((root / "velodyne").glob("*.bin"))]


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Sequence:
    root = tmp_path_factory.mktemp("bindings") / "seq"
    subprocess.run([str(tool("dslo_synth")), str(root), "--frames", str(FRAMES), "--columns", "900"],
                   check=True, capture_output=True)
    s = Sequence(root)
    assert len(s.scans) == FRAMES
    return s


@pytest.fixture(scope="module")
def model():
    return dslo.Model.load(str(WEIGHTS))


def run_stream(model, seq, options, scans=None):
    odo = dslo.Odometry(model, T_cam_lidar=seq.Tr, options=options)
    return [odo.push(s, timestamp=t) for s, t in zip(scans or seq.scans, seq.times)]


# (dslo_run flags, the same settings as OdometryOptions)
MODES = {
    "network": (["--no-refine"], {}),
    "refine": ([], {"enabled": True}),
    "cv_refine": (["--refine-prior", "cv"], {"enabled": True, "prior": "constant_velocity"}),
}


@pytest.mark.parametrize("mode", MODES)
def test_push_matches_dslo_run(model, seq, tmp_path, mode):
    flags, refine = MODES[mode]
    out = tmp_path / "poses.txt"
    subprocess.run([str(tool("dslo_run")), str(seq.root), "--weights", str(WEIGHTS), "--threads", "1",
                    "--quiet", "--out", str(out), "--format", "kitti", *flags],
                   check=True, capture_output=True, env={**os.environ, "OMP_WAIT_POLICY": "passive"})
    expected = np.loadtxt(out)

    opts = dslo.OdometryOptions(num_threads=1)
    for key, value in refine.items():
        setattr(opts.refine, key, getattr(dslo.RefinePrior, value) if key == "prior" else value)
    results = run_stream(model, seq, opts)
    got = np.array([r.T_world_cur[:3].reshape(12) for r in results])
    assert got.shape == expected.shape == (FRAMES, 12)
    # dslo_run prints 10 significant digits: the same poses to that precision.
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-7)

    assert results[0].status == dslo.FrameStatus.first_frame
    for prev, r, scan in zip(results, results[1:], seq.scans[1:]):
        if mode == "cv_refine":  # the network is not run: its status says ok, or the fallback
            assert r.status in (dslo.FrameStatus.ok, dslo.FrameStatus.refine_fallback)
        else:
            assert r.ok and r.status == dslo.FrameStatus.ok
        np.testing.assert_allclose(prev.T_world_cur @ r.T_prev_cur, r.T_world_cur, atol=1e-9)
        assert r.timings.total > 0 and r.points_in == len(scan) >= r.points_kept
        assert (r.points_kept > 0) == (mode != "cv_refine")  # cv: no network, no preprocessing
    statuses = {r.refine.status for r in results}
    if mode == "network":
        assert statuses == {dslo.RefineStatus.off}
    else:
        assert results[0].refine.status == dslo.RefineStatus.map_started
        assert dslo.RefineStatus.applied in statuses
        applied = [r for r in results if r.refine.status == dslo.RefineStatus.applied]
        assert all(r.refine.matched > 0 and r.refine.iterations > 0 and not r.refine.is_fallback
                   and r.timings.refine > 0 for r in applied)


def test_result_object(model, seq):
    assert not dslo.OdometryOptions().temporal  # the relay is off by default (config.hpp)
    opts = dslo.OdometryOptions(num_threads=1, temporal=True)
    assert opts.temporal and opts.reuse_pyramid and opts.num_threads == 1
    assert opts.scale_init and not dslo.OdometryOptions(scale_init=False).scale_init
    assert not opts.mirror_average and dslo.OdometryOptions(mirror_average=True).mirror_average
    odo = dslo.Odometry(model, T_cam_lidar=np.vstack([seq.Tr, [0, 0, 0, 1]]), options=opts)
    assert odo.options.temporal is True and odo.frames_since_reset == 0
    first = odo.push(seq.scans[0], timestamp=seq.times[0])
    r = odo.push(seq.scans[1], timestamp=seq.times[1])
    assert first.init == dslo.InitSource.none and r.init == dslo.InitSource.coarse
    assert r.status.name == "ok" and r.timestamp == seq.times[1] and odo.frames_since_reset == 2
    T = r.T_world_cur
    assert T.shape == (4, 4) and T.dtype == np.float64 and T.flags.writeable
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    T[:] = 0  # a copy: the result is unchanged
    assert r.T_world_cur[3, 3] == 1.0 and 0.5 < r.T_world_cur[2, 3] < 1.5  # ~1 m forward a frame
    t = r.timings.as_dict()
    assert set(t) == {"preprocess", "pyramid", "coarse", "level3", "level2", "level1", "level0",
                      "refine", "total"}
    assert t["total"] == r.timings.total > 0 and t["refine"] == 0
    assert "status=ok" in repr(r) and "refine=off" in repr(r)
    odo.reset()
    assert odo.frames_since_reset == 0
    assert odo.push(seq.scans[2], timestamp=seq.times[2]).status == dslo.FrameStatus.first_frame
    empty = odo.push(np.zeros((0, 4), np.float32), timestamp=seq.times[3])
    assert empty.status == dslo.FrameStatus.empty_frame and not empty.ok
    assert model.config.num_points == 2048 and len(model.config.levels) == 4
    assert model.path == str(WEIGHTS) and "dslo" in model.description.lower()
    assert odo.model.path == model.path


def header_fields(header: str, struct: str) -> list:
    """The data members of `struct` in include/dslo/HEADER (one declaration a line, maybe several
    declarators: `double a = 1, b = 2;`)."""
    import re
    text = (ROOT / "include" / "dslo" / header).read_text()
    body = text[text.index(f"struct {struct} {{"):]
    body = body[:body.index("\n};")]
    names = []
    for m in re.finditer(r"^  (?:bool|int|double|float|[A-Z]\w*) ([^;(]+);", body, re.M):
        names += [d.split("=")[0].strip() for d in m.group(1).split(",")]
    return names


def test_options_bind_every_field():
    """Every field of OdometryOptions and RefineOptions can be read and set from Python."""
    for header, struct, cls in (("config.hpp", "OdometryOptions", dslo.OdometryOptions),
                                ("refine.hpp", "RefineOptions", dslo.RefineOptions)):
        fields = header_fields(header, struct)
        assert len(fields) > 10, struct
        missing = [f for f in fields if not hasattr(cls(), f)]
        assert not missing, f"{struct} fields not bound in bindings/python/src/odometry.cpp: {missing}"
    opts = dslo.OdometryOptions(max_speed=50.0, relay=dslo.RelayMode.nearest,
                                refine=dslo.RefineOptions(enabled=True, map_voxel=0.5))
    assert opts.max_speed == 50.0 and opts.relay == dslo.RelayMode.nearest
    assert opts.refine.enabled and opts.refine.map_voxel == 0.5 and opts.refine.deskew
    opts.refine.prior = dslo.RefinePrior.constant_velocity  # nested fields change in place
    assert opts.refine.prior == dslo.RefinePrior.constant_velocity


def test_input_copy_rules(model, seq):
    """push() reads float32 rows in place; other dtypes and layouts are copied once (the same
    points: float32 -> float64 -> float32 is exact), with the same poses."""
    scans = seq.scans[:4]
    in_place = {
        "c_contiguous_xyzi": lambda a: a,
        "c_contiguous_xyz": lambda a: np.ascontiguousarray(a[:, :3]),
        "column_slice": lambda a: a[:, :3],
        "torch_tensor": lambda a: torch.from_numpy(a),
        "read_only": lambda a: np.frombuffer(a.tobytes(), np.float32).reshape(-1, 4),
    }
    copied = {
        "float64": lambda a: a.astype(np.float64),
        "fortran_order": lambda a: np.asfortranarray(a),
        "list": lambda a: a[:, :3].tolist(),
    }
    opts = dslo.OdometryOptions(num_threads=1)
    reference = [r.T_world_cur for r in run_stream(model, seq, opts, scans)]
    for name, make in {**in_place, **copied}.items():
        results = run_stream(model, seq, opts, [make(s) for s in scans])
        assert all(r.input_copied == (name in copied) for r in results), name
        for r, T in zip(results, reference):
            np.testing.assert_array_equal(r.T_world_cur, T, err_msg=name)


def test_errors_are_python_exceptions(model, seq, tmp_path):
    assert issubclass(dslo.Error, RuntimeError)
    missing = tmp_path / "missing.safetensors"
    with pytest.raises(dslo.Error, match=f"dslo: {missing}"):
        dslo.Model.load(str(missing))
    broken = tmp_path / "broken.safetensors"
    data = bytearray(WEIGHTS.read_bytes())
    data[len(data) // 2] ^= 0xFF
    broken.write_bytes(bytes(data))
    with pytest.raises(dslo.Error, match=str(broken)):
        dslo.Model.load(str(broken))
    with pytest.raises(dslo.Error, match="rotation"):
        dslo.Odometry(model, T_cam_lidar=np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(dslo.Error, match="max_rejections"):
        dslo.Odometry(model, options=dslo.OdometryOptions(max_rejections=0))
    with pytest.raises(ValueError, match="bottom row"):
        dslo.Odometry(model, T_cam_lidar=np.ones((4, 4)))
    with pytest.raises(ValueError, match="4x4 or 3x4"):
        dslo.Odometry(model, T_cam_lidar=np.eye(3))
    with pytest.raises(TypeError, match="no option named 'temporall'"):
        dslo.OdometryOptions(temporall=False)
    with pytest.raises(TypeError, match="no option named"):
        dslo.RefineOptions(enable=True)
    odo = dslo.Odometry(model)
    for bad in (np.zeros((5, 2), np.float32), np.zeros(12, np.float32)):
        with pytest.raises(ValueError, match=r"expected an \(N, 3\) or \(N, 4\) array"):
            odo.push(bad)
    nan_time = odo.push(seq.scans[0], timestamp=float("nan"))
    assert nan_time.status == dslo.FrameStatus.invalid_input


def test_gil_released_during_push(model, seq):
    """Python runs in the main thread while another thread is inside push(). The switch interval
    is raised so that, were the GIL held through a frame, the main thread could not run during
    one: any loop iteration stamped inside a push's window shows the release (no timing bound)."""
    odo = dslo.Odometry(model, T_cam_lidar=seq.Tr, options=dslo.OdometryOptions(num_threads=1))
    windows, stamps, done = [], [], threading.Event()

    def worker():
        for _ in range(2):
            odo.reset()
            for scan, t in zip(seq.scans, seq.times):
                t0 = time.perf_counter()
                odo.push(scan, timestamp=t)
                windows.append((t0, time.perf_counter()))
        done.set()

    old = sys.getswitchinterval()
    sys.setswitchinterval(1.0)
    try:
        th = threading.Thread(target=worker)
        th.start()
        while not done.is_set():
            stamps.append(time.perf_counter())
            time.sleep(0.0002)
        th.join()
    finally:
        sys.setswitchinterval(old)
    inside = sum(any(a < s < b for a, b in windows) for s in stamps)
    assert len(windows) == 2 * FRAMES and inside > 0


def test_streams_in_threads_match_sequential(model, seq):
    opts = dslo.OdometryOptions(num_threads=1)
    opts.refine.enabled = True
    expected = [r.T_world_cur for r in run_stream(model, seq, opts)]
    got = [None, None]

    def worker(i):
        got[i] = [r.T_world_cur for r in run_stream(model, seq, opts)]

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for poses in got:
        for a, b in zip(poses, expected):
            np.testing.assert_array_equal(a, b)

    # One stream pushed from two threads: the pushes are serialised (a lock), never interleaved.
    shared = dslo.Odometry(model, T_cam_lidar=seq.Tr, options=opts)
    statuses = []

    def pusher(scans):
        statuses.extend(shared.push(s, timestamp=0.0).status for s in scans)

    threads = [threading.Thread(target=pusher, args=(seq.scans[i::2],)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(statuses) == FRAMES and statuses.count(dslo.FrameStatus.first_frame) == 1


# --- the selection kernels against the PyTorch reference ---------------------------------------

def point_sets(kind: str, rng, b: int, n: int) -> np.ndarray:
    if kind == "uniform":
        return (rng.normal(size=(b, n, 3)) * 5).astype(np.float32)
    if kind == "grid":  # many equal distances: the tie rules decide
        return (rng.integers(-3, 4, size=(b, n, 3)) * 0.5).astype(np.float32)
    base = rng.normal(size=(b, n // 6, 3)).astype(np.float32)  # duplicated points
    return np.ascontiguousarray(base[:, rng.integers(0, n // 6, n)])


@pytest.mark.parametrize("kind", ["uniform", "grid", "duplicates"])
def test_selection_matches_reference(kind):
    rng = np.random.default_rng({"uniform": 1, "grid": 2, "duplicates": 3}[kind])
    x = point_sets(kind, rng, 2, 480)
    q = np.ascontiguousarray(x[:, ::3])
    tx, tq = torch.from_numpy(x), torch.from_numpy(q)
    for m in (1, 7, 160, 480):
        got = dslo.fps(x, m)
        assert got.dtype == np.int64 and got.shape == (2, m)
        np.testing.assert_array_equal(got, farthest_point_sample(tx, m).numpy(), err_msg=f"fps m={m}")
    for k in (1, 4, 16, 64, 300, 600):  # 300 and 600: beyond the grid kNN's k (the full sort)
        np.testing.assert_array_equal(dslo.knn(q, x, k), knn(tq, tx, k).numpy(), err_msg=f"knn k={k}")
    for r, k in ((0.0, 4), (0.4, 16), (1.0, 8), (2.5, 64), (50.0, 600)):
        np.testing.assert_array_equal(dslo.ball_query(q, x, r, k), ball_query(tq, tx, r, k).numpy(),
                                      err_msg=f"ball_query r={r} k={k}")


def test_selection_shapes_threads_and_errors():
    rng = np.random.default_rng(4)
    x = point_sets("uniform", rng, 5, 3000)
    q = np.ascontiguousarray(x[:, :700])
    # Unbatched input is the batch's first set; any thread count gives the same indices.
    np.testing.assert_array_equal(dslo.fps(x[0], 300), dslo.fps(x, 300)[0])
    np.testing.assert_array_equal(dslo.knn(q[1], x[1], 8), dslo.knn(q, x, 8)[1])
    np.testing.assert_array_equal(dslo.ball_query(q[2], x[2], 1.0, 8), dslo.ball_query(q, x, 1.0, 8)[2])
    for threads in (1, 2, 3):
        np.testing.assert_array_equal(dslo.fps(x, 300, num_threads=threads), dslo.fps(x, 300))
        np.testing.assert_array_equal(dslo.knn(q, x, 8, num_threads=threads), dslo.knn(q, x, 8))
        np.testing.assert_array_equal(dslo.ball_query(q[:2], x[:2], 1.0, 8, num_threads=threads),
                                      dslo.ball_query(q[:2], x[:2], 1.0, 8))
    # Tensors and float64 are accepted (the latter converted); an empty query set is fine.
    np.testing.assert_array_equal(dslo.knn(torch.from_numpy(q), torch.from_numpy(x), 8), dslo.knn(q, x, 8))
    np.testing.assert_array_equal(dslo.fps(x.astype(np.float64), 50), dslo.fps(x, 50))
    assert dslo.knn(np.zeros((0, 3), np.float32), x[0], 4).shape == (0, 4)
    assert dslo.fps(x[0], 0).shape == (0,)
    with pytest.raises(ValueError):  # like the reference
        farthest_point_sample(torch.from_numpy(x[:1, :10]), 11)
    with pytest.raises(ValueError, match="cannot sample 11 of 10"):
        dslo.fps(x[0, :10], 11)
    with pytest.raises(ValueError, match=r"\(n, 3\) or \(B, n, 3\)"):
        dslo.fps(np.zeros((10, 4), np.float32), 3)
    with pytest.raises(ValueError, match="same B"):
        dslo.knn(q[:2], x[:3], 4)
    with pytest.raises(ValueError, match="same B"):
        dslo.knn(q[0], x, 4)
    with pytest.raises(ValueError, match="k >= 1"):
        dslo.knn(q[0], x[0], 0)
    with pytest.raises(ValueError, match="radius >= 0"):
        dslo.ball_query(q[0], x[0], -1.0, 4)
    with pytest.raises(ValueError, match="no points"):
        dslo.knn(q[0], np.zeros((0, 3), np.float32), 4)


def test_package_version_and_model():
    assert dslo.__version__ == (ROOT / "CMakeLists.txt").read_text().split("project(dslo VERSION ")[1].split()[0]
    shipped = Path(dslo.default_model_path())
    assert shipped.read_bytes() == WEIGHTS.read_bytes()
    assert (shipped.parent / "MODEL_CARD.md").is_file()



def test_build_requirements_agree():
    """scripts/install_deps.sh installs the bindings' build tools that their pyproject requires
    (scripts/install_bindings.sh builds without isolation, with .venv's)."""
    import re
    pyproject = (ROOT / "bindings" / "python" / "pyproject.toml").read_text()
    requires = re.search(r"^\[build-system\]\nrequires = \[(.*)\]$", pyproject, re.M)
    line = re.search(r"^bindings_build=\((.*)\)$", (ROOT / "scripts" / "install_deps.sh").read_text(), re.M)
    assert requires and line, "no [build-system] requires, or no bindings_build=(...) line"
    assert re.findall(r'"([^"]+)"', line.group(1)) == re.findall(r'"([^"]+)"', requires.group(1))


def test_a_missing_frame_scales_the_start_as_the_reference_does(model, seq):
    """layer_graph.md A11: with a frame left out, the engine's pair after the gap starts from the
    previous pose scaled to the longer interval, as the PyTorch reference stream does (the same
    poses to float32 rounding); with scale_init off both start from it unscaled."""
    from dslo_ref.odometry import ReferenceOdometry, StreamOptions
    from dslo_ref.weights import load_folded_model
    frames = [0, 1, 2, 4, 5]   # frame 3 missing: the pair (2, 4) spans two intervals, (4, 5) one
    expect = {True: ["none", "coarse", "sequential", "sequential_scaled", "sequential_scaled"],
              False: ["none", "coarse", "sequential", "sequential", "sequential"]}
    for scale, inits in expect.items():
        # The relay on in both: the reference's default, the paper's method.
        odo = dslo.Odometry(model, T_cam_lidar=seq.Tr,
                            options=dslo.OdometryOptions(num_threads=1, scale_init=scale, temporal=True))
        ref = ReferenceOdometry(load_folded_model(str(WEIGHTS)), seq.Tr, StreamOptions(scale_init=scale))
        got_inits, want_inits = [], []
        for i in frames:
            got = odo.push(seq.scans[i], timestamp=seq.times[i])
            want = ref.push(seq.scans[i], float(seq.times[i]))
            assert got.status.name == want.status
            got_inits.append(got.init.name)
            want_inits.append(want.init)
            np.testing.assert_allclose(got.T_world_cur, want.T_world_cur, atol=2e-5)
        assert got_inits == want_inits == inits
