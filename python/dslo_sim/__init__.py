"""Simulated KITTI-like LiDAR sequences.

A procedural, seeded urban world is built in tiles along a real KITTI trajectory and ray cast by a
64-beam HDL-64E-like sensor; the output is a sequence in the KITTI odometry layout
(velodyne/NNNNNN.bin, calib.txt, times.txt, poses.txt). See ``python -m dslo_sim --help``.
"""
from .kitti_io import read_calib_tr, read_poses, write_poses, read_velodyne_bin, write_velodyne_bin
from .sensor import SensorModel
from .world import TiledWorld, WorldParams
from .simulate import simulate_sequence

__all__ = [
    "read_calib_tr", "read_poses", "write_poses", "read_velodyne_bin", "write_velodyne_bin",
    "SensorModel", "TiledWorld", "WorldParams", "simulate_sequence",
]
