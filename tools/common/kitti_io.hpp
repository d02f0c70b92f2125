#pragma once
// Readers for the KITTI odometry layout:
//   SEQ/velodyne/NNNNNN.bin  float32 x, y, z, intensity per point, little-endian, no header
//   SEQ/calib.txt            `Tr:` 3x4 row-major, Velodyne -> camera 0
//   SEQ/times.txt            one timestamp [s] a line
// Every error is a dslo::Error whose message names the file (and line) and the problem.
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace dslo::tools {

/// A KITTI sequence folder after the checks that need no scan to be read.
struct KittiSequence {
  std::string dir;
  std::vector<std::string> scan_paths;  ///< velodyne/NNNNNN.bin; scan_paths[i] is scan number i
  std::string calib_path;               ///< SEQ/calib.txt
  Eigen::Isometry3d T_cam_lidar = Eigen::Isometry3d::Identity();  ///< calib.txt `Tr` [m]
  std::vector<double> timestamps;  ///< times.txt [s]; empty when the file is absent
};

/// Opens a sequence: the folder must exist, hold velodyne/ with at least one .bin, and a
/// calib.txt with a valid `Tr:` line. Every *.bin must be named by its scan number (decimal,
/// any width: 000000.bin) and the numbers must run 0, 1, 2, ... without a gap, since scan i is
/// matched to line i of times.txt and of the ground truth; a stray name, a duplicate number or a
/// gap is an error naming the first one. times.txt is optional, but when present it must have
/// at least one line per scan.
KittiSequence open_kitti_sequence(const std::string& dir);

/// The scans NNNNNN<extension> of `folder` (lower case with the dot, ".bin"; file names match
/// it in any case), in number order, under the numbering rules of open_kitti_sequence (a stray
/// name, a duplicate number or a gap is an error naming the first one). Empty when the folder
/// holds no such file.
std::vector<std::string> list_numbered_scans(const std::string& folder,
                                             const std::string& extension);

/// DIR/times.txt, checked to hold at least `scans` timestamps; empty when there is no such file.
std::vector<double> read_times_for(const std::string& dir, std::size_t scans);

/// Reads one velodyne scan into `points` (4 floats a point; resized, capacity reused).
/// Throws when the file cannot be read or its size is not a multiple of 16 bytes.
void read_velodyne_bin(const std::string& path, std::vector<float>& points);

/// Writes `points` (4 floats a point) as a velodyne .bin.
void write_velodyne_bin(const std::string& path, const std::vector<float>& points);

/// The `Tr:` line of a KITTI calib.txt (Velodyne -> camera 0), as a rigid transform.
/// Throws when the file is missing, has no `Tr:` line, the line does not hold 12 numbers, a
/// number is beyond the float32 range, or the 3x3 part is not a rotation.
Eigen::Isometry3d read_calib_tr(const std::string& path);

/// A sensor-to-body transform written on a command line, one of
///   12 numbers  r00 r01 r02 tx r10 r11 r12 ty r20 r21 r22 tz  (3x4 row-major, like KITTI's Tr)
///    7 numbers  tx ty tz qx qy qz qw                           (TUM / ROS TF order)
///   identity    no rotation, no translation
///   flu         the axes of a ROS (REP 103) or Velodyne sensor, x forward, y left, z up, turned
///               into camera 0's x right, y down, z forward (KITTI's Tr without its offsets)
/// Numbers are separated by spaces or commas. Throws dslo::Error naming the problem (count, a
/// token that is not a number, a 3x3 part that is not a rotation, a zero quaternion).
Eigen::Isometry3d parse_sensor_to_body(const std::string& text);

/// Writes a calib.txt with P0..P3 (KITTI's sequence-00 intrinsics, for tools that expect them)
/// and the given `Tr`.
void write_calib(const std::string& path, const Eigen::Isometry3d& T_cam_lidar);

/// times.txt: one finite number a line (blank lines skipped). Throws naming the line.
std::vector<double> read_times(const std::string& path);
void write_times(const std::string& path, const std::vector<double>& timestamps);

/// Looks for ground truth of a sequence folder: SEQ/poses.txt, then the KITTI layout
/// SEQ/../poses/NAME.txt and SEQ/../../poses/NAME.txt (NAME = the folder's name).
/// Returns "" when none exists.
std::string find_ground_truth(const std::string& sequence_dir);

}  // namespace dslo::tools
