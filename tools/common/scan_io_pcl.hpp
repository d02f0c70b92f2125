#pragma once
// The .pcd / .ply reader of scan_io, behind a plain interface (no Eigen, no PCL types): it is
// compiled without the engine's -march=native, like Debian's PCL, so that no Eigen type of PCL's
// headers is laid out differently here than inside PCL's library.
#include <string>
#include <vector>

namespace dslo::tools {

/// A .pcd (`pcd` true) or .ply file's x, y, z (and intensity, else 0) as 4 floats a point.
/// Throws dslo::Error naming the file: cannot be opened, PCL cannot parse it, no x/y/z field.
void read_pcl_scan(const std::string& path, bool pcd, std::vector<float>& points);

}  // namespace dslo::tools
