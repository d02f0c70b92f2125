#include "scan_writers.hpp"

#include <cstdio>
#include <memory>

#include "dslo/error.hpp"

namespace dslo::tools {

namespace {

/// `header`, then the floats as they lie in memory (little-endian on every host libdslo runs on,
/// as KITTI's .bin assumes too).
void write_with_header(const std::string& path, const std::string& header,
                       const std::vector<float>& points) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> out(std::fopen(path.c_str(), "wb"), &std::fclose);
  if (!out) throw Error(path + ": cannot open for writing");
  const std::size_t n = points.size();
  if (std::fwrite(header.data(), 1, header.size(), out.get()) != header.size() ||
      (n > 0 && std::fwrite(points.data(), sizeof(float), n, out.get()) != n) ||
      std::fflush(out.get()) != 0) {
    throw Error(path + ": write error");
  }
}

}  // namespace

void write_pcd(const std::string& path, const std::vector<float>& points) {
  const std::string n = std::to_string(points.size() / 4);
  write_with_header(path,
                    "# .PCD v0.7 - Point Cloud Data file format\n"
                    "VERSION 0.7\n"
                    "FIELDS x y z intensity\n"
                    "SIZE 4 4 4 4\n"
                    "TYPE F F F F\n"
                    "COUNT 1 1 1 1\n"
                    "WIDTH " +
                        n + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + n + "\nDATA binary\n",
                    points);
}

void write_ply(const std::string& path, const std::vector<float>& points) {
  write_with_header(path,
                    "ply\nformat binary_little_endian 1.0\nelement vertex " +
                        std::to_string(points.size() / 4) +
                        "\nproperty float x\nproperty float y\nproperty float z\n"
                        "property float intensity\nend_header\n",
                    points);
}

}  // namespace dslo::tools
