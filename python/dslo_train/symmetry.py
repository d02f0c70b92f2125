"""Left-right mirror symmetry of a model: a diagnostic of where its drift comes from.

Driving is symmetric under a left-right reflection of the world (camera 0's x -> -x, M =
diag(-1, 1, 1)): the mirrored scans are those of the mirrored trajectory M P M. An estimator
without bias of its own therefore errs on a sequence and on its mirror alike, mirrored. A network
need not: its weights, or the simulated worlds it learnt from (traffic on one side, the sensor's
spin), may favour one side. The mirror test tells which part of the drift that is:

    python -m dslo_train.symmetry mirror SRC DST
        a KITTI-layout sequence folder (velodyne/*.bin, calib.txt, poses.txt, times.txt) mirrored:
        every scan through Tr^-1 M Tr (Velodyne frame), the poses M P M
    python -m dslo_train.evaluate --root MIRRORED_ROOT ...      the model on the mirrored scans
    python -m dslo_train.symmetry average GT EST EST_MIRRORED
        RTE / RRE and the rotation bias (dslo_train.metrics.rotation_bias) of the estimate, of the
        mirrored estimate reflected back (its relative poses M T M), and of their per-frame
        average (rotations: the midpoint on the geodesic; translations: the mean)

The average is test-time augmentation (two passes of the network), not what the engine runs; a
bias that both passes share in the same world direction (pitch, forward translation) survives
it, one tied to the network's left or right (yaw, roll, lateral) cancels. The trainer's
--mirror (dslo_train.data.Augmentation.mirror) is the way to make the network itself symmetric.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dslo_sim.kitti_io import read_calib_tr, read_poses, read_velodyne_bin, write_poses, write_velodyne_bin

from .metrics import kitti_metrics, relative_motions, rotation_bias

MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])  # camera 0's x -> -x; its own inverse


def mirror_sequence(src: str | Path, dst: str | Path) -> int:
    """Writes the mirror of the sequence folder src into dst (see the module's docstring).
    -> the number of scans. The files besides scans and poses (calib.txt, times.txt,
    source_frames.txt) are copied unchanged."""
    src, dst = Path(src), Path(dst)
    scans = sorted((src / "velodyne").glob("*.bin"))
    if not scans:
        raise FileNotFoundError(f"{src / 'velodyne'}: no .bin scans")
    (dst / "velodyne").mkdir(parents=True, exist_ok=True)
    for name in ("calib.txt", "times.txt", "source_frames.txt"):
        if (src / name).exists():
            shutil.copy(src / name, dst / name)
    Tr = read_calib_tr(src / "calib.txt")
    in_velodyne = np.linalg.inv(Tr) @ MIRROR @ Tr  # a reflection in the Velodyne frame
    write_poses(dst / "poses.txt", np.array([MIRROR @ p @ MIRROR for p in read_poses(src / "poses.txt")]))
    for path in scans:
        scan = read_velodyne_bin(path).astype(np.float64)
        scan[:, :3] = scan[:, :3] @ in_velodyne[:3, :3].T + in_velodyne[:3, 3]
        write_velodyne_bin(dst / "velodyne" / path.name, scan.astype(np.float32))
    return len(scans)


def compose(motions: np.ndarray) -> np.ndarray:
    """The trajectory (n+1, 4, 4) from the identity through the motions."""
    out = [np.eye(4)]
    for m in motions:
        out.append(out[-1] @ m)
    return np.array(out)


def mirror_average(est: np.ndarray, est_mirrored: np.ndarray) -> np.ndarray:
    """The per-frame average of a trajectory and of the estimate on the mirrored sequence,
    reflected back: rotations at the geodesic midpoint, translations the mean. -> trajectory."""
    if est.shape != est_mirrored.shape:
        raise ValueError(f"{len(est)} poses against {len(est_mirrored)} mirrored")
    a = relative_motions(est)
    b = np.einsum("ij,njk,kl->nil", MIRROR, relative_motions(est_mirrored), MIRROR)
    ra, rb = Rotation.from_matrix(a[:, :3, :3]), Rotation.from_matrix(b[:, :3, :3])
    mid = ra * Rotation.from_rotvec(0.5 * (ra.inv() * rb).as_rotvec())
    avg = np.tile(np.eye(4), (len(a), 1, 1))
    avg[:, :3, :3] = mid.as_matrix()
    avg[:, :3, 3] = 0.5 * (a[:, :3, 3] + b[:, :3, 3])
    return compose(avg)


def compare(gt: np.ndarray, est: np.ndarray, est_mirrored: np.ndarray) -> list:
    """Rows (name, metrics) for the estimate, the mirrored one reflected back, their average."""
    back = np.einsum("ij,njk,kl->nil", MIRROR, est_mirrored, MIRROR)
    rows = []
    for name, traj in (("estimate", est), ("mirrored, reflected back", back),
                       ("average", mirror_average(est, est_mirrored))):
        rows.append({"name": name, **kitti_metrics(traj, gt), **rotation_bias(traj, gt)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dslo_train.symmetry", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    m = sub.add_parser("mirror", help="mirror a sequence folder")
    m.add_argument("src")
    m.add_argument("dst")
    a = sub.add_parser("average", help="score an estimate, its mirror and their average")
    a.add_argument("gt", help="poses file of the original sequence")
    a.add_argument("est", help="poses estimated on the original sequence")
    a.add_argument("est_mirrored", help="poses estimated on the mirrored sequence")
    a.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.command == "mirror":
        print(f"{args.dst}: {mirror_sequence(args.src, args.dst)} scans mirrored")
        return 0
    rows = compare(read_poses(args.gt), read_poses(args.est), read_poses(args.est_mirrored))
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print("| | RTE [%] | RRE [deg/100 m] | rotation bias [deg a frame] (pitch / yaw / roll) |")
    print("|---|---|---|---|")
    for r in rows:
        bias = " / ".join(f"{x:+.4f}" for x in r["rotation_bias_deg"])
        print(f"| {r['name']} | {r['rte_pct']:.3f} | {r['rre_deg_per_100m']:.3f} | {bias} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
