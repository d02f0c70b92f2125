#include "pose_io.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>

#include <Eigen/Geometry>

#include "dslo/error.hpp"

namespace dslo::tools {

PoseFormat parse_pose_format(const std::string& name) {
  if (name == "kitti") return PoseFormat::kKitti;
  if (name == "tum") return PoseFormat::kTum;
  throw Error("unknown pose format '" + name + "' (expected kitti or tum)");
}

namespace {

/// Splits a line into doubles; returns false (and the offending token) if a token is not a number.
bool parse_numbers(const std::string& line, std::vector<double>& values, std::string& bad_token) {
  values.clear();
  std::istringstream in(line);
  std::string token;
  while (in >> token) {
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0' || !std::isfinite(v)) {
      bad_token = token;
      return false;
    }
    values.push_back(v);
  }
  return true;
}

bool is_blank(const std::string& line) {
  return line.find_first_not_of(" \t\r") == std::string::npos;
}

}  // namespace

Trajectory read_trajectory(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot open pose file");
  Trajectory trajectory;
  std::string line, bad_token;
  std::vector<double> v;
  std::size_t expected_fields = 0;  // fixed by the first pose line: 12 (KITTI) or 8 (TUM)
  for (std::size_t line_no = 1; std::getline(in, line); ++line_no) {
    if (is_blank(line)) continue;
    const auto first = line.find_first_not_of(" \t");
    if (line[first] == '#') {
      if (expected_fields == 12) {
        throw Error(path + ":" + std::to_string(line_no) + ": comment line in a KITTI pose file");
      }
      continue;
    }
    const std::string where = path + ":" + std::to_string(line_no) + ": ";
    if (!parse_numbers(line, v, bad_token)) {
      throw Error(where + "malformed pose line: '" + bad_token + "' is not a finite number");
    }
    if (expected_fields == 0) {
      if (v.size() != 12 && v.size() != 8) {
        throw Error(where + "malformed pose line: " + std::to_string(v.size()) +
                    " numbers (expected 12 for KITTI 3x4 or 8 for TUM)");
      }
      expected_fields = v.size();
    } else if (v.size() != expected_fields) {
      throw Error(where + "malformed pose line: " + std::to_string(v.size()) +
                  " numbers, expected " + std::to_string(expected_fields) + " like the first line");
    }
    Pose T = Pose::Identity();
    if (expected_fields == 12) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) T(r, c) = v[static_cast<std::size_t>(4 * r + c)];
    } else {
      // TUM: timestamp tx ty tz qx qy qz qw
      Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
      const double norm = q.norm();
      if (norm < 1e-9) throw Error(where + "malformed pose line: zero quaternion");
      q.coeffs() /= norm;
      T.topLeftCorner<3, 3>() = q.toRotationMatrix();
      T.topRightCorner<3, 1>() = Eigen::Vector3d(v[1], v[2], v[3]);
      trajectory.timestamps.push_back(v[0]);
    }
    trajectory.poses.push_back(T);
  }
  if (in.bad()) throw Error(path + ": read error");
  return trajectory;
}

void write_pose_line(std::FILE* out, PoseFormat format, const Pose& T, double timestamp) {
  if (format == PoseFormat::kKitti) {
    std::fprintf(out, "%.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e\n", T(0, 0),
                 T(0, 1), T(0, 2), T(0, 3), T(1, 0), T(1, 1), T(1, 2), T(1, 3), T(2, 0), T(2, 1),
                 T(2, 2), T(2, 3));
  } else {
    const Eigen::Quaterniond q(Eigen::Matrix3d(T.topLeftCorner<3, 3>()));
    std::fprintf(out, "%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", timestamp, T(0, 3), T(1, 3),
                 T(2, 3), q.x(), q.y(), q.z(), q.w());
  }
}

void write_trajectory(const std::string& path, PoseFormat format, const PoseList& poses,
                      const std::vector<double>& timestamps) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> out(std::fopen(path.c_str(), "w"), &std::fclose);
  if (!out) throw Error(path + ": cannot open for writing");
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const double t = i < timestamps.size() ? timestamps[i] : 0.1 * static_cast<double>(i);
    write_pose_line(out.get(), format, poses[i], t);
  }
  if (std::fflush(out.get()) != 0) throw Error(path + ": write error");
}

PoseList rebase(const PoseList& poses, std::size_t first, std::size_t last) {
  if (first > last || last >= poses.size()) {
    throw Error("pose range " + std::to_string(first) + ".." + std::to_string(last) +
                " does not fit " + std::to_string(poses.size()) + " poses");
  }
  const Pose origin_inv = poses[first].inverse();
  PoseList out;
  out.reserve(last - first + 1);
  for (std::size_t i = first; i <= last; ++i) out.push_back(origin_inv * poses[i]);
  return out;
}

std::vector<std::size_t> associate_by_timestamp(const std::vector<double>& est,
                                                const std::vector<double>& gt, double max_dt) {
  auto seconds = [](double t) {
    char text[48];
    std::snprintf(text, sizeof text, "%.6f", t);
    return std::string(text);
  };
  if (gt.empty()) throw Error("no ground-truth timestamps to align to");
  for (std::size_t i = 1; i < gt.size(); ++i)
    if (gt[i] < gt[i - 1])
      throw Error("ground-truth timestamps go back at pose " + std::to_string(i) + " (" +
                  seconds(gt[i - 1]) + " then " + seconds(gt[i]) + ")");
  std::vector<std::size_t> matched;
  matched.reserve(est.size());
  for (std::size_t i = 0; i < est.size(); ++i) {
    const auto after = std::lower_bound(gt.begin(), gt.end(), est[i]);
    auto nearest = after;
    if (after == gt.end() || (after != gt.begin() && est[i] - *(after - 1) <= *after - est[i]))
      nearest = after - 1;
    const double dt = std::abs(*nearest - est[i]);
    if (!(dt <= max_dt))
      throw Error("estimate pose " + std::to_string(i) + " (t = " + seconds(est[i]) +
                  " s) has no ground-truth pose within " + seconds(max_dt) +
                  " s (the nearest: t = " + seconds(*nearest) + " s)");
    const auto index = static_cast<std::size_t>(nearest - gt.begin());
    if (!matched.empty() && index <= matched.back())
      throw Error("estimate poses " + std::to_string(i - 1) + " and " + std::to_string(i) +
                  " match the same ground-truth pose (t = " + seconds(*nearest) +
                  " s): the estimate is denser than the ground truth, or its timestamps go back");
    matched.push_back(index);
  }
  return matched;
}

}  // namespace dslo::tools
