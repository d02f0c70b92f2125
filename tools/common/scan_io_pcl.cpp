#include "scan_io_pcl.hpp"

#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>

#include <pcl/PCLPointCloud2.h>
#include <pcl/console/print.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>

#include "dslo/error.hpp"

namespace dslo::tools {

namespace {

/// Field `f` of the point at `at`, converted to float (any of PCL's numeric types).
float field_value(const pcl::PCLPointField& f, const std::uint8_t* at) {
  auto get = [&](auto value) {
    std::memcpy(&value, at + f.offset, sizeof value);
    return static_cast<float>(value);
  };
  switch (f.datatype) {
    case pcl::PCLPointField::INT8:
      return get(std::int8_t{});
    case pcl::PCLPointField::UINT8:
      return get(std::uint8_t{});
    case pcl::PCLPointField::INT16:
      return get(std::int16_t{});
    case pcl::PCLPointField::UINT16:
      return get(std::uint16_t{});
    case pcl::PCLPointField::INT32:
      return get(std::int32_t{});
    case pcl::PCLPointField::UINT32:
      return get(std::uint32_t{});
    case pcl::PCLPointField::INT64:
      return get(std::int64_t{});
    case pcl::PCLPointField::UINT64:
      return get(std::uint64_t{});
    case pcl::PCLPointField::FLOAT32:
      return get(float{});
    case pcl::PCLPointField::FLOAT64:
      return get(double{});
    default:
      return 0.0f;
  }
}

std::size_t field_size(std::uint8_t datatype) {
  switch (datatype) {
    case pcl::PCLPointField::INT8:
    case pcl::PCLPointField::UINT8:
      return 1;
    case pcl::PCLPointField::INT16:
    case pcl::PCLPointField::UINT16:
      return 2;
    case pcl::PCLPointField::INT32:
    case pcl::PCLPointField::UINT32:
    case pcl::PCLPointField::FLOAT32:
      return 4;
    case pcl::PCLPointField::INT64:
    case pcl::PCLPointField::UINT64:
    case pcl::PCLPointField::FLOAT64:
      return 8;
    default:
      return 0;
  }
}

/// The header check PCL 1.13 does not do safely: its PCDReader crashes (SIGSEGV) on a file whose
/// header has no FIELDS line (an empty file, a text file, a truncated header). Returns what is
/// wrong, or "" when the header has a FIELDS line with at least one field and a DATA line.
std::string pcd_header_problem(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  bool fields = false;
  for (int lines = 0; lines < 64 && std::getline(in, line); ++lines) {
    std::istringstream words(line);
    std::string key, value;
    if (!(words >> key) || key[0] == '#') continue;
    if (key == "FIELDS" && (words >> value)) fields = true;
    if (key == "DATA") {
      if (!(words >> value) ||
          (value != "ascii" && value != "binary" && value != "binary_compressed"))
        return "its DATA line names no known encoding (ascii, binary, binary_compressed)";
      return fields ? "" : "its header has no FIELDS line before DATA";
    }
  }
  return fields ? "its header has no DATA line" : "no PCD header (no FIELDS and DATA lines)";
}

}  // namespace

void read_pcl_scan(const std::string& path, bool pcd, std::vector<float>& points) {
  if (!std::ifstream(path)) throw Error(path + ": cannot open scan");
  // PCL's own reasons for refusing a file are printed at error level just before ours; its
  // warnings and information (unknown PLY properties, ...) would only interleave with the run.
  pcl::console::setVerbosityLevel(pcl::console::L_ERROR);
  const char* kind = pcd ? "PCD" : "PLY";
  if (pcd) {
    if (const std::string problem = pcd_header_problem(path); !problem.empty())
      throw Error(path + ": unreadable PCD file: " + problem);
  }
  pcl::PCLPointCloud2 cloud;
  const int rc = pcd ? pcl::io::loadPCDFile(path, cloud) : pcl::io::loadPLYFile(path, cloud);
  if (rc < 0) throw Error(path + ": unreadable " + kind + " file (PCL's reader refused it)");
  const pcl::PCLPointField* xyz[3] = {nullptr, nullptr, nullptr};
  const pcl::PCLPointField* intensity = nullptr;
  for (const auto& f : cloud.fields) {
    if (field_size(f.datatype) == 0 || f.offset + field_size(f.datatype) > cloud.point_step)
      continue;  // a type we do not read, or a field outside the point: as if absent
    if (f.name == "x") xyz[0] = &f;
    if (f.name == "y") xyz[1] = &f;
    if (f.name == "z") xyz[2] = &f;
    if (f.name == "intensity") intensity = &f;
  }
  if (xyz[0] == nullptr || xyz[1] == nullptr || xyz[2] == nullptr) {
    std::string names;
    for (const auto& f : cloud.fields) names += (names.empty() ? "" : " ") + f.name;
    throw Error(path + ": " + kind + " file without numeric x, y and z fields (fields: " +
                (names.empty() ? "none" : names) + ")");
  }
  const std::size_t n = static_cast<std::size_t>(cloud.width) * cloud.height;
  points.resize(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    // Organized clouds may pad rows: row_step, not width * point_step, locates a row.
    const std::size_t row = cloud.width == 0 ? 0 : i / cloud.width;
    const std::size_t column = cloud.width == 0 ? 0 : i % cloud.width;
    const std::size_t offset = row * cloud.row_step + column * cloud.point_step;
    if (offset + cloud.point_step > cloud.data.size())
      throw Error(path + ": " + kind + " file is shorter than its header says");
    const std::uint8_t* at = cloud.data.data() + offset;
    for (int k = 0; k < 3; ++k)
      points[4 * i + static_cast<std::size_t>(k)] = field_value(*xyz[k], at);
    points[4 * i + 3] = intensity != nullptr ? field_value(*intensity, at) : 0.0f;
  }
}

}  // namespace dslo::tools
