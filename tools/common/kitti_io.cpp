#include "kitti_io.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>

#include "dslo/error.hpp"

namespace fs = std::filesystem;

namespace dslo::tools {

namespace {
using File = std::unique_ptr<std::FILE, int (*)(std::FILE*)>;

File open_file(const std::string& path, const char* mode) {
  return File(std::fopen(path.c_str(), mode), &std::fclose);
}

/// 12 numbers, 3x4 row-major, as a rigid transform; `where` prefixes the error message.
Eigen::Isometry3d rigid_from_3x4(const std::vector<double>& v, const std::string& where) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = v[static_cast<std::size_t>(4 * r + c)];
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  // KITTI's Tr is orthonormal to ~1e-6; anything far from a rotation is a broken file.
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-3 ||
      R.determinant() < 0) {
    throw Error(where + "the 3x3 part is not a rotation");
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.matrix() = M;
  return T;
}
}  // namespace

void read_velodyne_bin(const std::string& path, std::vector<float>& points) {
  std::error_code ec;
  const auto bytes = fs::file_size(path, ec);
  if (ec) throw Error(path + ": cannot read scan (" + ec.message() + ")");
  constexpr std::uintmax_t kPointBytes = 4 * sizeof(float);  // x, y, z, intensity
  if (bytes % kPointBytes != 0) {
    throw Error(path + ": bad velodyne scan size " + std::to_string(bytes) +
                " bytes, not a multiple of 16 (4 float32 a point)");
  }
  points.resize(static_cast<std::size_t>(bytes / sizeof(float)));
  File in = open_file(path, "rb");
  if (!in) throw Error(path + ": cannot open scan");
  if (bytes > 0 &&
      std::fread(points.data(), 1, static_cast<std::size_t>(bytes), in.get()) != bytes) {
    throw Error(path + ": short read");
  }
}

void write_velodyne_bin(const std::string& path, const std::vector<float>& points) {
  File out = open_file(path, "wb");
  if (!out) throw Error(path + ": cannot open for writing");
  const std::size_t n = points.size();
  if (n > 0 && std::fwrite(points.data(), sizeof(float), n, out.get()) != n) {
    throw Error(path + ": write error");
  }
}

Eigen::Isometry3d read_calib_tr(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot open calibration file");
  std::string line;
  for (std::size_t line_no = 1; std::getline(in, line); ++line_no) {
    if (line.rfind("Tr:", 0) != 0) continue;
    std::istringstream fields(line.substr(3));
    std::vector<double> v;
    std::string token;
    while (fields >> token) {
      char* end = nullptr;
      const double x = std::strtod(token.c_str(), &end);
      if (end == token.c_str() || *end != '\0' || !std::isfinite(x)) {
        throw Error(path + ":" + std::to_string(line_no) + ": malformed Tr line: '" + token +
                    "' is not a finite number");
      }
      if (!std::isfinite(static_cast<float>(x))) {  // libdslo transforms in float32
        throw Error(path + ":" + std::to_string(line_no) + ": malformed Tr line: '" + token +
                    "' is beyond the float32 range (libdslo computes in float32)");
      }
      v.push_back(x);
    }
    if (v.size() != 12) {
      throw Error(path + ":" + std::to_string(line_no) + ": malformed Tr line: " +
                  std::to_string(v.size()) + " numbers, expected 12 (3x4 row-major)");
    }
    return rigid_from_3x4(v, path + ":" + std::to_string(line_no) + ": malformed Tr line: ");
  }
  throw Error(path + ": no 'Tr:' line (the Velodyne -> camera-0 calibration)");
}

Eigen::Isometry3d parse_sensor_to_body(const std::string& text) {
  if (text == "identity") return Eigen::Isometry3d::Identity();
  if (text == "flu") {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    // camera x (right) = -sensor y (left), camera y (down) = -sensor z (up), camera z = sensor x.
    T.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
    return T;
  }
  std::string spaced = text;
  std::replace(spaced.begin(), spaced.end(), ',', ' ');
  std::istringstream fields(spaced);
  std::vector<double> v;
  std::string token;
  while (fields >> token) {
    char* end = nullptr;
    const double x = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0' || !std::isfinite(static_cast<float>(x)))
      throw Error("'" + token + "' is not a finite float32 number");
    v.push_back(x);
  }
  if (v.size() == 12) return rigid_from_3x4(v, "");
  if (v.size() == 7) {
    Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
    if (q.norm() < 1e-9) throw Error("zero quaternion (tx ty tz qx qy qz qw)");
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = q.normalized().toRotationMatrix();
    T.translation() = Eigen::Vector3d(v[0], v[1], v[2]);
    return T;
  }
  throw Error(std::to_string(v.size()) +
              " numbers; expected 12 (3x4 row-major, like KITTI's Tr), 7 (tx ty tz qx qy qz qw), "
              "'identity' or 'flu'");
}

void write_calib(const std::string& path, const Eigen::Isometry3d& T) {
  File out = open_file(path, "w");
  if (!out) throw Error(path + ": cannot open for writing");
  // KITTI sequence 00 rectified projection matrices (only Tr matters to libdslo).
  std::fprintf(
      out.get(),
      "P0: 7.188560e+02 0 6.071928e+02 0 0 7.188560e+02 1.852157e+02 0 0 0 1 0\n"
      "P1: 7.188560e+02 0 6.071928e+02 -3.861448e+02 0 7.188560e+02 1.852157e+02 0 0 0 1 0\n"
      "P2: 7.188560e+02 0 6.071928e+02 4.538225e+01 0 7.188560e+02 1.852157e+02 "
      "-1.130887e-01 0 0 1 3.779761e-03\n"
      "P3: 7.188560e+02 0 6.071928e+02 -3.372877e+02 0 7.188560e+02 1.852157e+02 "
      "2.369057e+00 0 0 1 4.915215e-03\n");
  const Eigen::Matrix4d& M = T.matrix();
  std::fprintf(out.get(), "Tr:");
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) std::fprintf(out.get(), " %.12e", M(r, c));
  std::fprintf(out.get(), "\n");
  if (std::fflush(out.get()) != 0) throw Error(path + ": write error");
}

std::vector<double> read_times(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot open times file");
  std::vector<double> times;
  std::string line;
  for (std::size_t line_no = 1; std::getline(in, line); ++line_no) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream fields(line);
    std::string token, extra;
    fields >> token;
    char* end = nullptr;
    const double t = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0' || !std::isfinite(t) || (fields >> extra)) {
      throw Error(path + ":" + std::to_string(line_no) +
                  ": malformed times line (expected one number): '" + line + "'");
    }
    times.push_back(t);
  }
  return times;
}

void write_times(const std::string& path, const std::vector<double>& timestamps) {
  File out = open_file(path, "w");
  if (!out) throw Error(path + ": cannot open for writing");
  for (double t : timestamps) std::fprintf(out.get(), "%.6e\n", t);
  if (std::fflush(out.get()) != 0) throw Error(path + ": write error");
}

std::vector<std::string> list_numbered_scans(const std::string& folder,
                                             const std::string& extension) {
  // Scan i is NNNNNN<extension> with NNNNNN = i: times.txt and the ground truth are matched
  // to the scans by position, so a stray name or a gap in the numbering would silently shift
  // every later frame against its timestamp and its ground truth. Both are refused.
  std::error_code ec;
  std::vector<std::pair<unsigned long, std::string>> numbered;
  std::vector<std::string> strays;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    std::string ext = entry.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (!entry.is_regular_file() || ext != extension) continue;
    const std::string stem = entry.path().stem().string();
    if (stem.empty() || stem.size() > 9 ||
        stem.find_first_not_of("0123456789") != std::string::npos)
      strays.push_back(entry.path().filename().string());
    else
      numbered.emplace_back(std::stoul(stem), entry.path().string());
  }
  if (ec) throw Error(folder + ": cannot list (" + ec.message() + ")");
  if (!strays.empty()) {
    std::sort(strays.begin(), strays.end());
    std::string names;
    for (std::size_t i = 0; i < strays.size() && i < 3; ++i) names += (i ? ", " : "") + strays[i];
    throw Error(folder + ": " + std::to_string(strays.size()) + " *" + extension +
                " file(s) not named by a scan number (NNNNNN" + extension + "): " + names +
                (strays.size() > 3 ? ", ..." : "") + "; move them out of the folder");
  }
  std::sort(numbered.begin(), numbered.end());
  auto scan_name = [&extension](unsigned long number) {
    char name[32];
    std::snprintf(name, sizeof name, "%06lu", number);
    return std::string(name) + extension;
  };
  std::size_t missing = 0, gaps = 0;
  std::string first_gap;
  for (std::size_t i = 0; i < numbered.size(); ++i) {
    const unsigned long expected = i == 0 ? 0 : numbered[i - 1].first + 1;
    if (i > 0 && numbered[i].first == numbered[i - 1].first) {
      throw Error(folder + ": two files for scan " + std::to_string(numbered[i].first) + ": " +
                  fs::path(numbered[i - 1].second).filename().string() + " and " +
                  fs::path(numbered[i].second).filename().string());
    }
    if (numbered[i].first != expected) {
      if (gaps++ == 0)
        first_gap = numbered[i].first - expected == 1
                        ? scan_name(expected)
                        : scan_name(expected) + " to " + scan_name(numbered[i].first - 1);
      missing += numbered[i].first - expected;
    }
  }
  if (gaps > 0) {
    throw Error(folder + ": the scan numbering has " + std::to_string(gaps) + " gap(s), " +
                std::to_string(missing) + " scan(s) missing (the first: " + first_gap +
                "); timestamps and ground truth are matched to scans by number, "
                "so the sequence must be complete from " +
                scan_name(0));
  }
  std::vector<std::string> paths;
  paths.reserve(numbered.size());
  for (auto& [number, path] : numbered) paths.push_back(std::move(path));
  return paths;
}

std::vector<double> read_times_for(const std::string& dir, std::size_t scans) {
  std::error_code ec;
  const fs::path times = fs::path(dir) / "times.txt";
  if (!fs::exists(times, ec)) return {};
  std::vector<double> timestamps = read_times(times.string());
  if (timestamps.size() < scans) {
    throw Error(times.string() + ": " + std::to_string(timestamps.size()) + " timestamps for " +
                std::to_string(scans) + " scans");
  }
  return timestamps;
}

KittiSequence open_kitti_sequence(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(dir + ": no such sequence folder");
  const fs::path velodyne = fs::path(dir) / "velodyne";
  if (!fs::is_directory(velodyne, ec)) {
    throw Error(velodyne.string() + ": missing velodyne/ folder (expected velodyne/NNNNNN.bin)");
  }
  KittiSequence seq;
  seq.dir = dir;
  seq.scan_paths = list_numbered_scans(velodyne.string(), ".bin");
  if (seq.scan_paths.empty()) throw Error(velodyne.string() + ": no scans (*.bin) found");
  seq.calib_path = (fs::path(dir) / "calib.txt").string();
  seq.T_cam_lidar = read_calib_tr(seq.calib_path);
  seq.timestamps = read_times_for(dir, seq.scan_paths.size());
  return seq;
}

std::string find_ground_truth(const std::string& sequence_dir) {
  fs::path dir = fs::absolute(fs::path(sequence_dir)).lexically_normal();
  if (dir.filename().empty()) dir = dir.parent_path();  // "SEQ/" -> "SEQ"
  const std::string name = dir.filename().string();
  const std::vector<fs::path> candidates = {
      dir / "poses.txt",
      dir.parent_path() / "poses" / (name + ".txt"),
      dir.parent_path().parent_path() / "poses" / (name + ".txt"),
  };
  std::error_code ec;
  for (const auto& c : candidates) {
    if (fs::is_regular_file(c, ec)) return c.string();
  }
  return "";
}

}  // namespace dslo::tools
