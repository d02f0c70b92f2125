#pragma once
// A sequence of LiDAR scans as dslo_run takes it, in either of two layouts:
//   KITTI    SEQ/velodyne/NNNNNN.EXT, numbered 0, 1, 2, ... without a gap (scan i is matched to
//            line i of times.txt and of the ground truth), SEQ/calib.txt, SEQ/times.txt
//   plain    SEQ/*.EXT, the scan files themselves (as KISS-ICP and ROS bag exports have them),
//            in name order with digit runs compared as numbers (2.pcd before 10.pcd)
// EXT is one of .bin (KITTI float32 x, y, z, intensity), .pcd or .ply (read through PCL: see
// scan_io.hpp), one format a sequence. calib.txt and times.txt are optional in both layouts.
// Only names are looked at here; reading a scan is scan_io's job.
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace dslo::tools {

enum class ScanFormat { kBin, kPcd, kPly };

/// ".bin", ".pcd", ".ply".
const char* extension(ScanFormat format) noexcept;

/// The format of a scan file name by its extension (case-insensitive); false for anything else.
bool scan_format_of(const std::string& path, ScanFormat& format);

struct ScanSequence {
  std::string dir;       ///< as given
  std::string scan_dir;  ///< SEQ/velodyne (KITTI layout) or SEQ (plain)
  bool kitti_layout = false;
  ScanFormat format = ScanFormat::kBin;
  std::vector<std::string> scan_paths;  ///< scan_paths[i] is frame i
  std::string calib_path;               ///< SEQ/calib.txt when present, else ""
  Eigen::Isometry3d T_cam_lidar = Eigen::Isometry3d::Identity();  ///< its `Tr`, else identity
  std::vector<double> timestamps;  ///< SEQ/times.txt [s], one a scan; empty when absent
};

/// Opens a sequence folder: SEQ/velodyne/ when it exists (KITTI layout), else the scan files of
/// SEQ itself. Throws dslo::Error naming the folder and the problem: no such folder, no scans,
/// scans of more than one format, a numbering that does not run 0, 1, 2, ... (KITTI layout),
/// a bad calib.txt, a times.txt with fewer lines than scans.
ScanSequence open_scan_sequence(const std::string& dir);

/// a < b with runs of digits compared by value: "2.pcd" < "10.pcd", "scan_9" < "scan_10".
bool natural_less(const std::string& a, const std::string& b);

}  // namespace dslo::tools
