#pragma once
// Reading one scan of a ScanSequence (scan_sequence.hpp) into the float array Odometry::push
// takes. KITTI .bin is read here; .pcd and .ply through PCL's io library, in tools built where
// PCL was found at configure time (DSLO_WITH_PCL); elsewhere they are refused before the first
// frame with a message saying so.
#include <string>
#include <vector>

#include "scan_sequence.hpp"

namespace dslo::tools {

/// True when this build reads `format`: .bin always, .pcd and .ply when built with PCL.
bool can_read(ScanFormat format) noexcept;

/// Throws dslo::Error "PATH: built without PCL: .pcd scans need ..." when !can_read(format).
void require_readable(ScanFormat format, const std::string& path);

/// Reads one scan into `points`, 4 floats a point: x, y, z, intensity (0 where the file has
/// none; .pcd and .ply fields of any numeric type are converted). Non-finite points are kept
/// (Odometry::push drops them). Throws dslo::Error naming the file and the problem.
void read_scan(const std::string& path, ScanFormat format, std::vector<float>& points);

}  // namespace dslo::tools
