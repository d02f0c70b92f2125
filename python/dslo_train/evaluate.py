"""Odometry accuracy on KITTI-format sequences (simulated 07-10 by default):

    python -m dslo_train.evaluate --root data/sim/sequences --seqs 07,08,09,10 \
        [--weights models/dslo_default.safetensors] [--out data/eval] [--methods dslo,kiss_icp,lagged_gt]

Methods, each writing OUT/NN/METHOD.txt (KITTI poses):
  dslo       the C++ engine through the first built dslo_run (build/, build-tools/, build-*/;
             never a mock build), after a parity gate: its first 6 poses equal the PyTorch
             reference's on the same weights within 1e-3, or the run stops; the PyTorch
             reference stream (dslo_ref.odometry) when none is built; the table says which
  kiss_icp   KISS-ICP's Python API on the same Velodyne scans (defaults, no de-skewing since the
             simulated scans are instantaneous, --threads), poses moved into camera 0 with Tr
  lagged_gt  the floor: each frame moves as the previous frame truly moved
  dslo_temporal, dslo_relay_nearest, dslo_no_seq
             the engine with one of the paper's switches changed (C++ engine only); dslo runs
             the library's defaults, whose relay is off (OdometryOptions::temporal; dslo_temporal
             is the paper's method, dslo_no_temporal the default spelt out)
  dslo_mirror  the engine with test-time mirror averaging (dslo_run --mirror-average: the network
             also on the scans mirrored left-right, the two poses averaged; C++ engine only);
             dslo_refine_mirror: and the refinement after it (as dslo_refine)
  dslo_refine  the engine with the scan-to-map refinement after the network (dslo_run --refine,
             docs/refinement.md); dslo_refine_seed: and the network's next pair starts from the
             refined pose; cv_refine: the same refinement from constant velocity, the network
             not run (what the network contributes). No de-skewing: the simulated scans are
             instantaneous (as for kiss_icp); dslo_refine_default: dslo_run's own default, which
             decides from the first moving frames whether to de-skew
--drop every2 | gaps03: the sequences with frames dropped (every second one; random gaps of
0-3 frames, seed 0), written once as sequences of symbolic links beside --root (ROOT_every2/NN,
with their own poses.txt and times.txt), so that every method runs the same frames.
Metrics: dslo_eval EST GT --json when built, else dslo_train.metrics (the same devkit metric);
"forward ratio" is dslo_train.metrics.forward_motion_ratio's mean per-frame ratio of estimated to
true forward motion (below 1: motion under-estimated); "rotation bias" is
dslo_train.metrics.rotation_bias: the mean frame-to-frame rotation error, pitch / yaw / roll in
camera 0's axes [deg a frame], the part of the error that accumulates into drift.
ms/frame is the median time of one frame in the method's own loop at --threads (dslo_run: the
per-frame latency it reports, model load and file reading excluded; KISS-ICP: register_frame), on
whatever else the machine runs at the time.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dslo_sim.kitti_io import read_poses, write_poses

from .data import KittiSequence
from .metrics import forward_motion_ratio, kitti_metrics, lagged_ground_truth, rotation_bias

REPO = Path(__file__).resolve().parents[2]   # python/dslo_train/evaluate.py -> the checkout


def find_binaries(name: str) -> list:
    """Built tools, the project build (build/) first. Builds linked against a mock engine (any
    path with "mock") are never used."""
    out = []
    for pattern in (f"build/tools/{name}", f"build/tools/*/{name}", f"build-tools/tools/{name}",
                    f"build-tools/tools/*/{name}", f"build-*/tools/{name}"):
        for p in sorted(glob.glob(str(REPO / pattern))):
            if "mock" not in p and os.access(p, os.X_OK) and Path(p).is_file() and p not in out:
                out.append(p)
    return out


def find_binary(name: str) -> str | None:
    hits = find_binaries(name)
    return hits[0] if hits else None


def dslo_run_command(binary: str, seq_dir: Path, weights: str, out: Path, extra=(), threads: int = 1) -> list:
    """dslo_run as every DSLO method and the parity gate run it: no progress display."""
    return [binary, str(seq_dir), "--weights", weights, "--out", str(out), "--threads", str(threads),
            "--quiet", *extra]


def reported_median_ms(log: str) -> float | None:
    """The per-frame median latency dslo_run's summary reports ("latency  median 26.3 ms, ...")."""
    for line in log.splitlines():
        if line.startswith("latency"):
            try:
                return float(line.split("median", 1)[1].split("ms", 1)[0])
            except (IndexError, ValueError):
                return None
    return None


def engine_agrees(binary: str, seq_dir: Path, weights: str, frames: int = 6, tol: float = 1e-3) -> tuple:
    """Parity gate: dslo_run's poses on the first frames must match the PyTorch reference stream
    on the same weights (max abs difference of the 3x4 pose entries <= tol), so a stale or mock
    build never reports numbers as DSLO's. The network alone: --no-refine. -> (agrees, max difference or error text)."""
    import tempfile
    seq = KittiSequence(seq_dir)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "poses.txt"
        r = subprocess.run(dslo_run_command(binary, seq_dir, weights, out,
                                            ["--no-refine", "--last", str(frames - 1)]),
                           capture_output=True, text=True)
        if r.returncode != 0:
            return False, f"exit {r.returncode}: {r.stderr.strip()[-300:]}"
        cpp = read_poses(out)
        ref = _python_poses(seq, weights, frames)
    if cpp.shape != ref.shape:
        return False, f"{len(cpp)} poses for {frames} frames"
    diff = float(np.abs(cpp[:, :3, :4] - ref[:, :3, :4]).max())
    return diff <= tol, diff


# ---- methods ---------------------------------------------------------------------------------------
# The engine's ablation switches (docs/network.md "Switches") as extra methods: C++ engine only.
# dslo_run refines by default (docs/refinement.md): the network's methods switch it off.
DSLO_VARIANTS = {"dslo": ["--no-refine"], "dslo_no_temporal": ["--no-refine", "--no-temporal"],
                 "dslo_temporal": ["--no-refine", "--temporal"],
                 "dslo_relay_nearest": ["--no-refine", "--relay", "nearest"],
                 "dslo_no_seq": ["--no-refine", "--no-sequential-init"],
                 "dslo_mirror": ["--no-refine", "--mirror-average"],
                 "dslo_refine_mirror": ["--refine", "--no-deskew", "--mirror-average"],
                 "dslo_refine": ["--refine", "--no-deskew"],
                 "dslo_refine_default": ["--refine"],
                 "dslo_refine_seed": ["--refine", "--refine-seed", "--no-deskew"],
                 "cv_refine": ["--refine", "--refine-prior", "cv", "--no-deskew"]}


def kept_frames(n: int, mode: str, seed: int = 0) -> list:
    """The frames a --drop mode keeps of n: every2 keeps 0, 2, 4, ...; gaps03 skips a random 0-3
    frames after each kept one (uniform, numpy's default generator with `seed`)."""
    if mode == "every2":
        return list(range(0, n, 2))
    if mode == "gaps03":
        rng = np.random.default_rng(seed)
        out, i = [], 0
        while i < n:
            out.append(i)
            i += 1 + int(rng.integers(0, 4))
        return out
    raise SystemExit(f"--drop: expected every2 or gaps03, got {mode!r}")


def dropped_sequence(src: Path, dst: Path, mode: str) -> Path:
    """dst: src with only kept_frames(); velodyne/ holds symbolic links to src's scans, renamed
    consecutively; poses.txt and times.txt the kept rows (frame 0 is kept: the poses stay
    relative to it). Written once; an existing complete dst is reused."""
    seq = KittiSequence(src)
    keep = kept_frames(len(seq), mode)
    if (dst / "poses.txt").exists() and len(list((dst / "velodyne").glob("*.bin"))) == len(keep):
        return dst
    (dst / "velodyne").mkdir(parents=True, exist_ok=True)
    for j, i in enumerate(keep):
        link = dst / "velodyne" / f"{j:06d}.bin"
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(seq.scan_paths[i].resolve())
    (dst / "calib.txt").write_text((src / "calib.txt").read_text())
    times = (src / "times.txt").read_text().split()
    (dst / "times.txt").write_text("".join(times[i] + "\n" for i in keep))
    write_poses(dst / "poses.txt", seq.poses[keep])
    (dst / "source_frames.txt").write_text("".join(f"{i}\n" for i in keep))
    return dst


def run_dslo_cpp(binary: str, seq_dir: Path, weights: str, out: Path, n: int, extra: list = (),
                 threads: int = 1):
    t0 = time.perf_counter()
    r = subprocess.run(dslo_run_command(binary, seq_dir, weights, out, extra, threads),
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"dslo_run failed ({r.returncode}): {r.stderr.strip()[-500:]}")
    ms = reported_median_ms(r.stderr)
    return read_poses(out), ms if ms is not None else 1e3 * dt / n


def _python_poses(seq: KittiSequence, weights: str, frames: int | None = None, times: list | None = None):
    import torch
    from dslo_ref.odometry import ReferenceOdometry, StreamOptions
    from dslo_ref.weights import load_folded_model
    torch.set_num_threads(1)
    # The library's default stream: the relay off (include/dslo/config.hpp, OdometryOptions::temporal).
    odo = ReferenceOdometry(load_folded_model(weights), seq.Tr[:3, :4], StreamOptions(temporal=False))
    poses, stamps = [], seq.timestamps()
    for i in range(len(seq) if frames is None else frames):
        scan = seq.scan(i)
        t0 = time.perf_counter()
        res = odo.push(scan, stamps[i])   # dslo_run's timestamps: the same intervals
        if times is not None:
            times.append(time.perf_counter() - t0)
        if res.status == "ok":
            poses.append(res.T_world_cur)
        else:   # first frame (identity) or an empty one (repeat the previous pose)
            poses.append(poses[-1] if poses else np.eye(4))
    return np.stack(poses)


def run_dslo_python(seq: KittiSequence, weights: str, out: Path):
    times = []
    poses = _python_poses(seq, weights, None, times)
    write_poses(out, poses)
    return poses, 1e3 * float(np.mean(times[1:] if len(times) > 1 else times))


def run_kiss_icp(seq: KittiSequence, out: Path, threads: int = 1):
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP
    cfg = KISSConfig()
    cfg.data.deskew = False
    cfg.registration.max_num_threads = threads
    cfg.mapping.voxel_size = cfg.data.max_range / 100.0   # what KISS-ICP's own pipeline picks
    odo = KissICP(cfg)
    Tr, Tr_inv = seq.Tr, np.linalg.inv(seq.Tr)
    poses, times = [], []
    for i in range(len(seq)):
        pts = seq.scan(i)[:, :3].astype(np.float64)
        t0 = time.perf_counter()
        odo.register_frame(pts, np.zeros(len(pts)))
        times.append(time.perf_counter() - t0)
        # KISS-ICP's pose is the Velodyne's in the first scan's Velodyne frame: into camera 0.
        poses.append(Tr @ odo.last_pose @ Tr_inv)
    poses = np.stack(poses)
    write_poses(out, poses)
    return poses, 1e3 * float(np.median(times))


def score(est_path: Path, gt_path: Path, est: np.ndarray, gt: np.ndarray, dslo_eval: str | None) -> dict:
    if dslo_eval:
        r = subprocess.run([dslo_eval, str(est_path), str(gt_path), "--json"], capture_output=True, text=True)
        if r.returncode == 0:
            j = json.loads(r.stdout)
            return {"rte_pct": j["rte_pct"], "rre_deg_per_100m": j["rre_deg_per_100m"],
                    "segments": j["segments"], "metric": "dslo_eval"}
        print(f"dslo_eval failed ({r.returncode}), using the Python metric: {r.stderr.strip()[-300:]}", file=sys.stderr)
    return {**kitti_metrics(est, gt), "metric": "python"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_train.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", default=str(REPO / "data" / "sim" / "sequences"))
    ap.add_argument("--seqs", default="07,08,09,10")
    ap.add_argument("--weights", default=str(REPO / "models" / "dslo_default.safetensors"))
    ap.add_argument("--out", default=str(REPO / "data" / "eval"))
    ap.add_argument("--methods", default="dslo,kiss_icp,lagged_gt")
    ap.add_argument("--engine", default="auto", choices=["auto", "cpp", "python"],
                    help="dslo through dslo_run (cpp), the PyTorch reference (python), or cpp when built")
    ap.add_argument("--json", default=None, help="also write the rows as JSON here")
    ap.add_argument("--dslo-run", default=None,
                    help="the dslo_run binary to use (default: the first built one, build/ first; it must "
                         "pass the parity gate)")
    ap.add_argument("--threads", type=int, default=1,
                    help="threads of dslo_run and KISS-ICP (the parity gate runs at 1)")
    ap.add_argument("--drop", default="", help="every2 or gaps03: run on the frame-dropped sequences")
    ap.add_argument("--reuse", default="",
                    help="comma-separated methods whose poses and timing an earlier run left in OUT "
                         "(NN/METHOD.txt and NN/METHOD.json) are scored again instead of rerun, "
                         "e.g. kiss_icp after a retraining")
    args = ap.parse_args(argv)
    if args.drop:
        root = Path(args.root)
        dropped = root.parent / f"{root.name}_{args.drop}"
        for name in args.seqs.split(","):
            dropped_sequence(root / name, dropped / name, args.drop)
        args.root = str(dropped)
    methods = args.methods.split(",")
    reuse = {m for m in args.reuse.split(",") if m}
    dslo_run = None
    if any(m in DSLO_VARIANTS for m in methods) and args.engine != "python":
        first_seq = Path(args.root) / args.seqs.split(",")[0]
        # The first build found is the one scored: a build that disagrees stops the run rather
        # than handing it to an older build that still agrees (a stale build-*/ once scored a
        # stream change that build/ had and the reference had not yet).
        dslo_run = args.dslo_run or find_binary("dslo_run")
        if dslo_run:
            ok, detail = engine_agrees(dslo_run, first_seq, args.weights)
            print(f"parity gate {dslo_run}: {'pass' if ok else 'FAIL'} ({detail})", file=sys.stderr)
            if not ok:
                raise SystemExit(f"{dslo_run} disagrees with the PyTorch reference on {first_seq} "
                                 f"({detail}): rebuild it (scripts/build.sh) or name one with --dslo-run")
        if args.engine == "cpp" and not dslo_run:
            raise SystemExit("--engine cpp: no dslo_run is built (build/, build-tools/, build-*/; scripts/build.sh)")
    dslo_eval = find_binary("dslo_eval")
    rows = []
    for name in args.seqs.split(","):
        seq_dir = Path(args.root) / name
        seq = KittiSequence(seq_dir)
        gt = seq.poses[: len(seq)]
        gt_path = Path(args.out) / name / "gt.txt"
        gt_path.parent.mkdir(parents=True, exist_ok=True)
        write_poses(gt_path, gt)
        path_m = float(np.sum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)))
        for method in methods:
            est_path = gt_path.with_name(f"{method}.txt")
            engine = ""
            sidecar = est_path.with_suffix(".json")
            if method in reuse:
                if not (est_path.exists() and sidecar.exists()):
                    raise SystemExit(f"--reuse {method}: {est_path} or {sidecar} missing (run it once without --reuse)")
                meta = json.loads(sidecar.read_text())
                est, ms, engine = read_poses(est_path), meta["ms_per_frame"], meta["engine"] + " (reused run)"
                if len(est) != len(seq):
                    raise SystemExit(f"--reuse {method}: {est_path} has {len(est)} poses for {len(seq)} frames")
            elif method == "dslo":
                est, ms = None, None
                if dslo_run:
                    try:
                        est, ms = run_dslo_cpp(dslo_run, seq_dir, args.weights, est_path, len(seq),
                                               DSLO_VARIANTS["dslo"], args.threads)
                        engine = "C++ dslo_run"
                    except RuntimeError as e:
                        if args.engine == "cpp":
                            raise
                        print(f"{e}; falling back to the PyTorch reference", file=sys.stderr)
                if est is None:
                    est, ms = run_dslo_python(seq, args.weights, est_path)
                    engine = "PyTorch reference"
            elif method in DSLO_VARIANTS:
                if not dslo_run:
                    raise SystemExit(f"{method}: the switches run on the C++ engine only, and no dslo_run is built")
                est, ms = run_dslo_cpp(dslo_run, seq_dir, args.weights, est_path, len(seq),
                                       DSLO_VARIANTS[method], args.threads)
                engine = "C++ dslo_run " + " ".join(DSLO_VARIANTS[method])
            elif method == "kiss_icp":
                est, ms = run_kiss_icp(seq, est_path, args.threads)
                engine = "kiss-icp (Python API)"
            elif method == "lagged_gt":
                est, ms = lagged_ground_truth(gt), 0.0
                write_poses(est_path, est)
                engine = "oracle"
            else:
                raise SystemExit(f"unknown method {method!r}")
            if method not in reuse:
                sidecar.write_text(json.dumps({"engine": engine, "ms_per_frame": ms, "frames": len(seq),
                                               "threads": args.threads}))
            m = {**score(est_path, gt_path, est, gt, dslo_eval), **forward_motion_ratio(est, gt),
                 **rotation_bias(est, gt)}
            row = {"seq": name, "method": method, "engine": engine, "frames": len(seq), "path_m": path_m,
                   "ms_per_frame": ms, **m}
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    print_table(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def _bias(v) -> str:
    return " / ".join(f"{x:+.4f}" for x in v)


def print_table(rows: list) -> None:
    print("| seq | method | engine | frames | path [m] | RTE [%] | RRE [deg/100 m] | forward ratio | "
          "rotation bias [deg a frame] (pitch / yaw / roll) | ms/frame | metric |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seq']} | {r['method']} | {r['engine']} | {r['frames']} | {r['path_m']:.0f} | "
              f"{r['rte_pct']:.3f} | {r['rre_deg_per_100m']:.3f} | {r['forward_ratio_mean']:.3f} | "
              f"{_bias(r['rotation_bias_deg'])} | {r['ms_per_frame']:.0f} | {r['metric']} |")
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        print(f"| mean | {m} | | {sum(r['frames'] for r in sel)} | {sum(r['path_m'] for r in sel):.0f} | "
              f"{np.mean([r['rte_pct'] for r in sel]):.3f} | {np.mean([r['rre_deg_per_100m'] for r in sel]):.3f} | "
              f"{np.mean([r['forward_ratio_mean'] for r in sel]):.3f} | "
              f"{_bias(np.mean([r['rotation_bias_deg'] for r in sel], axis=0))} | "
              f"{np.mean([r['ms_per_frame'] for r in sel]):.0f} | |")


if __name__ == "__main__":
    sys.exit(main())
