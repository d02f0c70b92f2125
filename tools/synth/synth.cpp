#include "synth.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "common/kitti_io.hpp"
#include "common/scan_writers.hpp"
#include "dslo/error.hpp"

namespace dslo::tools {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kPathStep = 0.05;      // path sampling [m]
constexpr double kSensorHeight = 1.73;  // Velodyne above the ground on the KITTI car [m]

/// SplitMix64: a tiny, portable, deterministic generator (the layout must not depend on the
/// standard library's distributions, which differ between implementations).
class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next() {
    std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  double normal() {  // Box-Muller
    const double u1 = std::max(uniform(), 1e-300), u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
  }

 private:
  std::uint64_t state_;
};

/// Heading of the S-curve at arc length s: gentle turns of +-0.25 rad over 150 m.
double heading_at(double s) { return 0.25 * std::sin(2.0 * kPi * s / 150.0); }

/// Small body roll and pitch from the road surface [rad], so the motion is 6-DoF.
double roll_at(double s) { return 0.010 * std::sin(s / 7.0); }
double pitch_at(double s) { return 0.008 * std::sin(s / 11.0); }

double path_margin(const SynthOptions& o) { return o.max_range_m + 30.0; }

}  // namespace

Eigen::Isometry3d synthetic_T_cam_lidar() {
  // Axis permutation Velodyne (x fwd, y left, z up) -> camera (x right, y down, z fwd),
  // then a small mounting error like KITTI's (~0.5 deg) and KITTI's lever arm.
  Eigen::Matrix3d permute;
  permute << 0, -1, 0,  //
      0, 0, -1,         //
      1, 0, 0;
  const Eigen::Matrix3d mount =
      Eigen::AngleAxisd(0.008, Eigen::Vector3d(0.3, 1.0, -0.4).normalized()).toRotationMatrix();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = mount * permute;
  T.translation() = Eigen::Vector3d(-0.012, -0.054, -0.292);
  return T;
}

SyntheticSequence::SyntheticSequence(const SynthOptions& options) : options_(options) {
  const auto& o = options_;
  if (o.frames < 1) throw Error("synthetic sequence: frames must be >= 1");
  if (o.beams < 1 || o.columns < 8)
    throw Error("synthetic sequence: need >= 1 beam and >= 8 columns");
  if (!(o.rate_hz > 0) || !(o.speed_mps >= 0) || !(o.max_range_m > 1) || !(o.range_noise_m >= 0)) {
    throw Error("synthetic sequence: rate, speed, range and noise must be positive");
  }
  // Sample the path from well behind the start to well past the end, so the scene surrounds
  // the sensor at every frame. Heading is integrated with the midpoint rule.
  const double margin = path_margin(o);
  const double length = (o.frames - 1) * o.speed_mps / o.rate_hz;
  const auto samples = static_cast<std::size_t>((length + 2 * margin) / kPathStep) + 2;
  path_.resize(samples);
  const std::size_t origin = static_cast<std::size_t>(margin / kPathStep);  // s = 0
  path_[origin] = {Eigen::Vector2d::Zero(), heading_at(0)};
  for (std::size_t i = origin + 1; i < samples; ++i) {
    const double s_mid = (static_cast<double>(i - origin) - 0.5) * kPathStep;
    const double h = heading_at(s_mid);
    path_[i] = {path_[i - 1].position + kPathStep * Eigen::Vector2d(std::cos(h), std::sin(h)),
                heading_at(static_cast<double>(i - origin) * kPathStep)};
  }
  for (std::size_t i = origin; i-- > 0;) {
    const double s_mid = (static_cast<double>(i) - static_cast<double>(origin) + 0.5) * kPathStep;
    const double h = heading_at(s_mid);
    path_[i] = {path_[i + 1].position - kPathStep * Eigen::Vector2d(std::cos(h), std::sin(h)),
                heading_at((static_cast<double>(i) - static_cast<double>(origin)) * kPathStep)};
  }
  build_scene();
}

SyntheticSequence::PathPoint SyntheticSequence::path_at(double s) const {
  const double margin = path_margin(options_);
  const double u = std::clamp((s + margin) / kPathStep, 0.0, static_cast<double>(path_.size() - 2));
  const auto i = static_cast<std::size_t>(u);
  const double f = u - static_cast<double>(i);
  return {(1 - f) * path_[i].position + f * path_[i + 1].position,
          (1 - f) * path_[i].heading + f * path_[i + 1].heading};
}

void SyntheticSequence::build_scene() {
  SplitMix64 rng(options_.seed * 0x100000001B3ull + 17);
  const double margin = path_margin(options_);
  const double s_begin = -margin + 5;
  const double s_end = (options_.frames - 1) * options_.speed_mps / options_.rate_hz + margin - 5;

  auto place = [&](double s, double lateral) {  // lateral > 0: left of the path
    const PathPoint p = path_at(s);
    const Eigen::Vector2d left(-std::sin(p.heading), std::cos(p.heading));
    return std::make_pair(Eigen::Vector2d(p.position + lateral * left), p.heading);
  };

  for (int side : {-1, 1}) {
    // Building facades: blocks of 8-25 m with gaps, inner face 10-14 m from the path.
    for (double s = s_begin; s < s_end;) {
      const double block = rng.uniform(8, 25), depth = 6.0;
      const double offset = rng.uniform(10, 14);
      const auto [center, yaw] = place(s + block / 2, side * (offset + depth / 2));
      boxes_.push_back({center, yaw, block / 2, depth / 2, rng.uniform(5, 15),
                        static_cast<float>(rng.uniform(0.3, 0.6))});
      s += block + (rng.uniform() < 0.2 ? rng.uniform(10, 20) : rng.uniform(1, 5));
    }
    // Parked cars along the kerb.
    for (double s = s_begin; s < s_end; s += rng.uniform(6, 12)) {
      if (rng.uniform() < 0.5) continue;
      const auto [center, yaw] = place(s, side * rng.uniform(4.4, 5.2));
      boxes_.push_back({center, yaw + rng.uniform(-0.08, 0.08), 2.2, 0.9, 1.5,
                        static_cast<float>(rng.uniform(0.6, 0.9))});
    }
    // Trees and bushes on the verge, between the kerb and the facades.
    for (double s = s_begin; s < s_end; s += rng.uniform(5, 12)) {
      const auto [center, yaw] = place(s, side * rng.uniform(7.8, 9.5));
      (void)yaw;
      poles_.push_back({center, rng.uniform(0.3, 0.8), rng.uniform(1.0, 4.0)});
    }
    // Poles (street lights, signs).
    for (double s = s_begin; s < s_end; s += rng.uniform(15, 30)) {
      const auto [center, yaw] = place(s, side * rng.uniform(6.5, 7.5));
      (void)yaw;
      poles_.push_back({center, rng.uniform(0.12, 0.2), rng.uniform(5, 8)});
    }
  }
}

Eigen::Isometry3d SyntheticSequence::T_world_lidar(int frame) const {
  const double s = frame * options_.speed_mps / options_.rate_hz;
  const PathPoint p = path_at(s);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(p.heading, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch_at(s), Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll_at(s), Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(p.position.x(), p.position.y(), kSensorHeight);
  return T;
}

Pose SyntheticSequence::ground_truth(int frame) const {
  const Eigen::Isometry3d Tr = synthetic_T_cam_lidar();
  return (Tr * T_world_lidar(0).inverse() * T_world_lidar(frame) * Tr.inverse()).matrix();
}

void SyntheticSequence::scan(int frame, std::vector<float>& points) const {
  const auto& o = options_;
  const Eigen::Isometry3d T = T_world_lidar(frame);
  const Eigen::Vector3d origin = T.translation();
  const Eigen::Matrix3d R = T.linear();
  const double max_t = o.max_range_m;

  // Only primitives that can be within range of this sensor position; for boxes, the sensor
  // origin in the box frame (yaw about z) once a frame, not once a ray.
  struct BoxInView {
    const Box* box;
    double cos_yaw, sin_yaw, ox, oy;
  };
  std::vector<BoxInView> boxes;
  for (const auto& b : boxes_) {
    const double reach = max_t + std::hypot(b.half_length, b.half_width);
    const Eigen::Vector2d rel = origin.head<2>() - b.center;
    if (rel.squaredNorm() >= reach * reach) continue;
    const double cy = std::cos(b.yaw), sy = std::sin(b.yaw);
    boxes.push_back({&b, cy, sy, cy * rel.x() + sy * rel.y(), -sy * rel.x() + cy * rel.y()});
  }
  std::vector<const Pole*> poles;
  for (const auto& p : poles_) {
    if ((p.center - origin.head<2>()).squaredNorm() < (max_t + 1) * (max_t + 1))
      poles.push_back(&p);
  }

  SplitMix64 noise(o.seed * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(frame) + 1);
  points.clear();
  points.reserve(static_cast<std::size_t>(o.beams) * static_cast<std::size_t>(o.columns) * 4);
  for (int b = 0; b < o.beams; ++b) {
    const double elevation =
        (o.beams == 1 ? o.elevation_max_deg
                      : o.elevation_max_deg +
                            (o.elevation_min_deg - o.elevation_max_deg) * b / (o.beams - 1)) *
        kPi / 180.0;
    for (int c = 0; c < o.columns; ++c) {
      const double azimuth = 2.0 * kPi * c / o.columns;
      const Eigen::Vector3d d_lidar(std::cos(elevation) * std::cos(azimuth),
                                    std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const Eigen::Vector3d d = R * d_lidar;  // world direction, unit length
      double t_hit = max_t;
      float intensity = 0.f;
      if (d.z() < -1e-9) {  // ground plane z = 0
        const double t = -origin.z() / d.z();
        if (t < t_hit) {
          t_hit = t;
          intensity = 0.2f;
        }
      }
      for (const BoxInView& view : boxes) {
        // Ray in the box frame (yaw about z): slabs in x, y, z.
        const Box* box = view.box;
        const double cy = view.cos_yaw, sy = view.sin_yaw, ox = view.ox, oy = view.oy;
        const double dx = cy * d.x() + sy * d.y(), dy = -sy * d.x() + cy * d.y();
        double t0 = 0, t1 = t_hit;
        auto slab = [&](double o0, double dd, double lo, double hi) {
          if (std::abs(dd) < 1e-12) return o0 >= lo && o0 <= hi;
          double ta = (lo - o0) / dd, tb = (hi - o0) / dd;
          if (ta > tb) std::swap(ta, tb);
          t0 = std::max(t0, ta);
          t1 = std::min(t1, tb);
          return t0 <= t1;
        };
        if (slab(ox, dx, -box->half_length, box->half_length) &&
            slab(oy, dy, -box->half_width, box->half_width) &&
            slab(origin.z(), d.z(), 0.0, box->height) && t0 > 0 && t0 < t_hit) {
          t_hit = t0;
          intensity = box->intensity;
        }
      }
      for (const Pole* pole : poles) {
        // |rel + t d_xy|^2 = r^2, nearest positive root, hit below the top.
        const Eigen::Vector2d rel = origin.head<2>() - pole->center;
        const Eigen::Vector2d dxy = d.head<2>();
        const double a = dxy.squaredNorm();
        if (a < 1e-12) continue;
        const double bq = rel.dot(dxy), cq = rel.squaredNorm() - pole->radius * pole->radius;
        const double disc = bq * bq - a * cq;
        if (disc < 0) continue;
        const double t = (-bq - std::sqrt(disc)) / a;
        const double z = origin.z() + t * d.z();
        if (t > 0 && t < t_hit && z >= 0 && z <= pole->height) {
          t_hit = t;
          intensity = 0.7f;
        }
      }
      const double range = t_hit + o.range_noise_m * noise.normal();
      if (t_hit >= max_t || range <= 0.5) continue;  // no return, or inside the minimum range
      const Eigen::Vector3d p = range * d_lidar;
      points.push_back(static_cast<float>(p.x()));
      points.push_back(static_cast<float>(p.y()));
      points.push_back(static_cast<float>(p.z()));
      points.push_back(intensity);
    }
  }
}

void write_synthetic_sequence(const std::string& dir, const SynthOptions& options,
                              ScanFormat format, bool plain_layout) {
  const SyntheticSequence seq(options);
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path scan_dir = plain_layout ? fs::path(dir) : fs::path(dir) / "velodyne";
  fs::create_directories(scan_dir, ec);
  if (ec) throw Error(dir + ": cannot create the sequence folder (" + ec.message() + ")");
  std::vector<float> points;
  std::vector<double> times;
  PoseList poses;
  for (int i = 0; i < seq.frames(); ++i) {
    seq.scan(i, points);
    char name[32];
    std::snprintf(name, sizeof name, "%06d%s", i, extension(format));
    const std::string path = (scan_dir / name).string();
    if (format == ScanFormat::kPcd)
      write_pcd(path, points);
    else if (format == ScanFormat::kPly)
      write_ply(path, points);
    else
      write_velodyne_bin(path, points);
    times.push_back(seq.timestamp(i));
    poses.push_back(seq.ground_truth(i));
  }
  write_calib((fs::path(dir) / "calib.txt").string(), synthetic_T_cam_lidar());
  write_times((fs::path(dir) / "times.txt").string(), times);
  write_trajectory((fs::path(dir) / "poses.txt").string(), PoseFormat::kKitti, poses);
  // The same ground truth with its timestamps, for tools that pair poses by time (evo,
  // dslo_eval on part of a sequence).
  write_trajectory((fs::path(dir) / "poses_tum.txt").string(), PoseFormat::kTum, poses, times);
}

}  // namespace dslo::tools
