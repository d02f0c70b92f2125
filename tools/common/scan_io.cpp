#include "scan_io.hpp"

#include "dslo/error.hpp"
#include "kitti_io.hpp"
#if DSLO_TOOLS_WITH_PCL
#include "scan_io_pcl.hpp"
#endif

namespace dslo::tools {

bool can_read(ScanFormat format) noexcept {
  return format == ScanFormat::kBin || DSLO_TOOLS_WITH_PCL;
}

void require_readable(ScanFormat format, const std::string& path) {
  if (can_read(format)) return;
  throw Error(path + ": built without PCL: " + extension(format) +
              " scans need PCL's io library (Debian: libpcl-dev) when the tools are configured "
              "(cmake -DDSLO_WITH_PCL=ON, the default); or convert the scans to KITTI .bin "
              "(float32 x, y, z, intensity)");
}

void read_scan(const std::string& path, ScanFormat format, std::vector<float>& points) {
  if (format == ScanFormat::kBin) {
    read_velodyne_bin(path, points);
    return;
  }
  require_readable(format, path);
#if DSLO_TOOLS_WITH_PCL
  read_pcl_scan(path, format == ScanFormat::kPcd, points);
#endif
}

}  // namespace dslo::tools
