"""KITTI-format sequences, the preprocessed frame cache and the training samples (chains of
consecutive frames).

A sequence folder is KITTI's layout: ``velodyne/NNNNNN.bin`` (float32 x, y, z, intensity in the
Velodyne frame), ``calib.txt`` (``Tr`` maps Velodyne to camera 0) and ground-truth poses either as
``poses.txt`` in the folder (what dslo_sim writes) or as ``<root>/poses/NN.txt`` (KITTI's own
layout, ``root/sequences/NN``). The same code reads the real dataset and the simulated one.

Training does not read scans: it reads a cache of preprocessed frames, one ``NN.npy`` of shape
(frames, N, 3) float32 per sequence (camera-0 frame, dslo_ref.preprocess with the frame's index in
the sequence), plus ``NN.poses.npy`` (frames, 4, 4). The N-point sample is ``perm[k % n]`` for
k < N over one seeded shuffle ``perm`` of the n survivors, which does not depend on N, so the first
M < N points of a cached frame are exactly the M-point sample: one 8192-point cache serves every
smaller config with the same seed and crop.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dslo_ref.preprocess import preprocess
from dslo_sim.kitti_io import read_calib_tr, read_poses, read_velodyne_bin


class KittiSequence:
    """One sequence in KITTI layout (real or simulated)."""

    def __init__(self, seq_dir: str | Path, poses_path: str | Path | None = None):
        self.dir = Path(seq_dir)
        self.Tr = read_calib_tr(self.dir / "calib.txt")
        self.scan_paths = sorted((self.dir / "velodyne").glob("*.bin"))
        if poses_path is None:
            local = self.dir / "poses.txt"
            kitti = self.dir.parent.parent / "poses" / f"{self.dir.name}.txt"
            poses_path = local if local.exists() else kitti
        self.poses = read_poses(poses_path) if Path(poses_path).exists() else None
        if self.poses is not None and len(self.poses) < len(self.scan_paths):
            raise ValueError(f"{self.dir}: {len(self.scan_paths)} scans but {len(self.poses)} poses")

    def __len__(self) -> int:
        return len(self.scan_paths)

    def scan(self, i: int) -> np.ndarray:
        return read_velodyne_bin(self.scan_paths[i])

    def timestamps(self) -> list:
        """[s] a scan: times.txt, else 0.1 s a frame (as dslo_run reads a sequence)."""
        path = self.dir / "times.txt"
        if path.exists():
            values = [float(v) for v in path.read_text().split()]
            if len(values) >= len(self):
                return values
        return [0.1 * i for i in range(len(self))]


def build_cache(frames, n: int, Tr: np.ndarray, poses: np.ndarray, cfg: dict, out_stem: str | Path,
                log=None, meta: dict | None = None) -> None:
    """Preprocess n (frame index, Velodyne scan) pairs (an iterator: scans are not kept) into
    ``out_stem.npy`` / ``.poses.npy`` / ``.frames.npy`` / ``.json`` (with ``meta``'s entries:
    the simulator's world version of simulated scans, say).

    Written to a temporary name and renamed at the end, so a cache file is always complete."""
    out_stem = Path(out_stem)
    out_stem.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_stem.with_name(out_stem.name + ".partial.npy")
    arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=(n, cfg["num_points"], 3))
    index = []
    for k, (i, scan) in enumerate(frames):
        pts, survivors = preprocess(scan, Tr[:3, :4], cfg, i)
        arr[k] = pts
        index.append((int(i), int(survivors)))
        if k == n - 1:
            break
        if log and (k % 200 == 0 or k == n - 1):
            log(f"{out_stem.name}: frame {i} ({k + 1}/{n}), {survivors} points after crop")
    arr.flush()
    del arr
    frame_ids = np.array([i for i, _ in index])
    np.save(out_stem.with_name(out_stem.name + ".poses.npy"), poses[frame_ids])
    np.save(out_stem.with_name(out_stem.name + ".frames.npy"), frame_ids)
    (out_stem.with_name(out_stem.name + ".json")).write_text(json.dumps(
        {"num_points": cfg["num_points"], "sample_seed": cfg["sample_seed"], "preprocess": cfg["preprocess"],
         "min_survivors": int(min(s for _, s in index)), **(meta or {})}))
    tmp.rename(out_stem.with_name(out_stem.name + ".npy"))


class CachedSequence:
    """A cached sequence: points(k) -> (N, 3) float32 camera-0 points; pose(k) -> 4x4."""

    def __init__(self, stem: str | Path):
        stem = Path(stem)
        self.name = stem.name
        self.points = np.load(stem.with_name(stem.name + ".npy"), mmap_mode="r")
        self.poses = np.load(stem.with_name(stem.name + ".poses.npy"))
        self.frames = np.load(stem.with_name(stem.name + ".frames.npy"))

    @property
    def num_points(self) -> int:
        return self.points.shape[1]

    def __len__(self) -> int:
        return len(self.points)

    def frame_points(self, k: int, m: int) -> np.ndarray:
        """The m-point sample of entry k (the first m of its cached N-point sample)."""
        return np.array(self.points[k, :m])

    def consecutive(self, k: int, span: int) -> bool:
        """True when cached entries k .. k+span are consecutive frames of the sequence."""
        return k + span < len(self.frames) and self.frames[k + span] - self.frames[k] == span


class LiveSequence:
    """A KITTI-layout sequence preprocessed on the fly (no cache): the same interface as
    CachedSequence, for data sets too large to cache, e.g. the real KITTI odometry scans."""

    def __init__(self, seq: KittiSequence, cfg: dict):
        if seq.poses is None:
            raise ValueError(f"{seq.dir}: no ground-truth poses")
        self.seq, self.cfg = seq, cfg
        self.name = seq.dir.name
        self.poses = seq.poses[: len(seq)]
        self.frames = np.arange(len(seq))

    @property
    def num_points(self) -> int:
        return self.cfg["num_points"]

    def __len__(self) -> int:
        return len(self.seq)

    def frame_points(self, k: int, m: int) -> np.ndarray:
        return preprocess(self.seq.scan(k), self.seq.Tr[:3, :4], self.cfg, k)[0][:m]

    def consecutive(self, k: int, span: int) -> bool:
        return k + span < len(self.seq)


# ---- augmentation ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Augmentation:
    """Small random rigid motions in the manner of PWCLO-Net's training: a yaw about the vertical
    (camera y) axis and small roll/pitch [rad], a translation mostly along x [m]. Standard
    deviations, each draw clipped at twice its deviation.

    ``mirror``: the probability that a whole sample is mirrored left-right (camera x -> -x: every
    frame, and every ground truth T -> M T M, M = diag(-1, 1, 1)). The task is symmetric under
    that reflection; the simulated worlds (traffic on one side, the sensor's spin) are not, and
    the shipped model's drift on simulated 07-10 is mostly a bias of one sign on every sequence,
    in yaw and roll among others: the two rotations the reflection flips, so a model trained on
    both worlds cannot keep such a bias. 0 (the default) draws exactly what the trainer drew
    before (models/MODEL_CARD.md's recipe)."""
    yaw_sigma: float = 0.05
    tilt_sigma: float = 0.01
    trans_sigma: tuple = (0.5, 0.1, 0.05)
    mirror: float = 0.0

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        def clipped(sigma):
            return float(np.clip(rng.normal(0.0, sigma), -2 * sigma, 2 * sigma))
        ax, ay, az = clipped(self.tilt_sigma), clipped(self.yaw_sigma), clipped(self.tilt_sigma)
        cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
        Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        A = np.eye(4)
        A[:3, :3] = Rz @ Ry @ Rx
        A[:3, 3] = [clipped(s) for s in self.trans_sigma]
        return A


def transform(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    return (points @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, with w >= 0 (docs/network.md, training loss)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q) / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def chain_pairs(chain: int) -> tuple:
    """The pairs (reference, source) of a sample of chain + 1 consecutive frames 0 .. chain:
    every consecutive pair in order, then the skip pair (0, 2). chain = 2 is docs/network.md's
    three-frame sample: (0, 1), (1, 2), (0, 2)."""
    if chain < 2:
        raise ValueError(f"a sample chains at least 2 pairs (docs/network.md's three frames), got {chain}")
    return tuple((j, j + 1) for j in range(chain)) + ((0, 2),)


class ChainDataset(torch.utils.data.Dataset):
    """chain + 1 consecutive frames (t .. t+chain) a sample; chain = 2 is docs/network.md's three
    frames (t, t+1, t+2) ("Training loss"), a longer chain is layer_graph.md A10.

    Returns ``points`` (chain+1, M, 3) float32 and the ground truth of the pairs in
    ``chain_pairs(chain)`` order: ``q_gt`` (P, 4) with w >= 0 and ``t_gt`` (P, 3), each the pose
    of the pair's source (later frame) in its reference: ``T_ref_src = P_ref^-1 P_src``.

    Augmentation moves every frame but the first by an independent random rigid motion A:
    points p' = A p, and every ground truth becomes ``A_ref T_ref_src A_src^-1`` (A_t = I).
    A frame that is the source of one pair and the reference of the next carries the same
    motion in both, as the network's relayed state requires.
    A mirrored sample (``Augmentation.mirror``) is then reflected as a whole, its first frame too.
    """

    def __init__(self, sequences: list, num_points: int, augment: Augmentation | None = None, seed: int = 0,
                 chain: int = 2):
        self.sequences = sequences
        self.num_points = num_points
        self.augment = augment
        self.seed = seed
        self.chain = chain
        self.pairs = chain_pairs(chain)
        self.epoch = 0
        self.index = [(s, k) for s, seq in enumerate(sequences) for k in range(len(seq) - chain)
                      if seq.consecutive(k, chain)]
        for seq in sequences:
            if seq.num_points < num_points:
                raise ValueError(f"sequence {seq.name} has {seq.num_points} points a frame < {num_points}")

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, item: int):
        s, k = self.index[item]
        seq = self.sequences[s]
        frames = self.chain + 1
        pts = [seq.frame_points(k + j, self.num_points) for j in range(frames)]
        poses = [seq.poses[k + j] for j in range(frames)]
        A = [np.eye(4) for _ in range(frames)]
        if self.augment is not None:
            # For chain 2 this draws exactly what the three-frame sampler drew (A_1, then A_2).
            rng = np.random.default_rng([self.seed, self.epoch, s, k])
            A[1:] = [self.augment.sample(rng) for _ in range(frames - 1)]
            pts = [transform(p, a) if j else p for j, (p, a) in enumerate(zip(pts, A))]
            if self.augment.mirror > 0 and rng.random() < self.augment.mirror:
                # Points M A p, so every A becomes M A; the ground truth then is M T M (M = M^-1).
                M = np.diag([-1.0, 1.0, 1.0, 1.0])
                A = [M @ a for a in A]
                pts = [p * np.array([-1.0, 1.0, 1.0], dtype=np.float32) for p in pts]
        q_gt, t_gt = [], []
        for r, c in self.pairs:
            T = A[r] @ np.linalg.inv(poses[r]) @ poses[c] @ np.linalg.inv(A[c])
            q_gt.append(matrix_to_quat_wxyz(T[:3, :3]))
            t_gt.append(T[:3, 3])
        return {
            "points": torch.from_numpy(np.stack(pts)),
            "q_gt": torch.tensor(np.stack(q_gt), dtype=torch.float32),
            "t_gt": torch.tensor(np.stack(t_gt), dtype=torch.float32),
        }
