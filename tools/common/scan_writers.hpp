#pragma once
// Writers of the scan formats dslo_run reads besides KITTI .bin (scan_io.hpp), without PCL:
// for dslo_synth --scan-format and the tests. 4 floats a point in: x, y, z, intensity.
#include <string>
#include <vector>

namespace dslo::tools {

/// A binary PCD v0.7 file, fields x y z intensity (float32), one row (unorganized).
void write_pcd(const std::string& path, const std::vector<float>& points);

/// A binary little-endian PLY file, one vertex element with float x, y, z, intensity.
void write_ply(const std::string& path, const std::vector<float>& points);

}  // namespace dslo::tools
