#pragma once
// Synthetic scenes for the refinement tests: boxes, vertical poles and a ground plane, seen by a
// spinning 64-beam sensor whose pose may change during the sweep (motion distortion), so the
// de-skew has something to undo. Deterministic; analytic ray casting, no dependency.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <vector>

#include <Eigen/Geometry>

namespace dslo::refine::test {

struct Box {
  Eigen::Vector3d lo, hi;
};
struct Pole {
  double x, y, radius, height;
};

struct Scene {
  bool ground = true;  ///< the plane z = 0
  std::vector<Box> boxes;
  std::vector<Pole> poles;

  /// Distance along the unit ray (o, d) to the first surface, or +inf.
  [[nodiscard]] double cast(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                            double max_range) const {
    double best = max_range;
    if (ground && d.z() < -1e-9) best = std::min(best, -o.z() / d.z());
    for (const Box& b : boxes) {
      double t0 = 0, t1 = best;
      bool hit = true;
      for (int a = 0; a < 3 && hit; ++a) {
        if (std::abs(d(a)) < 1e-12) {
          hit = o(a) >= b.lo(a) && o(a) <= b.hi(a);
          continue;
        }
        double ta = (b.lo(a) - o(a)) / d(a), tb = (b.hi(a) - o(a)) / d(a);
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
        hit = t0 <= t1;
      }
      if (hit && t0 > 0 && t0 < best) best = t0;
    }
    for (const Pole& p : poles) {
      const double ox = o.x() - p.x, oy = o.y() - p.y;
      const double a = d.x() * d.x() + d.y() * d.y();
      if (a < 1e-12) continue;
      const double b = ox * d.x() + oy * d.y(), c = ox * ox + oy * oy - p.radius * p.radius;
      const double disc = b * b - a * c;
      if (disc < 0) continue;
      const double t = (-b - std::sqrt(disc)) / a;
      const double z = o.z() + t * d.z();
      if (t > 0 && t < best && z >= 0 && z <= p.height) best = t;
    }
    return best < max_range ? best : std::numeric_limits<double>::infinity();
  }
};

/// A street along x: ground, facades on both sides with gaps, a cross street's facades, parked
/// cars and poles; every direction constrained.
inline Scene street(double length = 400) {
  Scene s;
  std::uint64_t state = 12345;
  auto uniform = [&state]() {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(state >> 11) / static_cast<double>(1ull << 53);
  };
  for (double x = -length / 2; x < length / 2; x += 14.0) {
    for (int side = -1; side <= 1; side += 2) {
      if (uniform() < 0.2) continue;  // a gap
      const double setback = 8 + 4 * uniform(), depth = 6, len = 8 + 4 * uniform();
      const double y0 = side * setback, y1 = side * (setback + depth);
      s.boxes.push_back(
          {{x, std::min(y0, y1), 0}, {x + len, std::max(y0, y1), 6 + 12 * uniform()}});
      if (uniform() < 0.5) {  // a parked car
        const double cx = x + 8 * uniform(), cy = side * 5.0;
        s.boxes.push_back({{cx, cy - 0.9, 0}, {cx + 4.2, cy + 0.9, 1.5}});
      }
      if (uniform() < 0.6) s.poles.push_back({x + 7, side * 6.5, 0.12, 5});
    }
  }
  return s;
}

/// A tunnel along x: ground, two walls and a ceiling, with nothing along it: translation along
/// x is not observable.
inline Scene tunnel(double length = 2000) {
  Scene s;
  s.boxes.push_back({{-length / 2, 6.3, -1}, {length / 2, 7.3, 8}});
  s.boxes.push_back({{-length / 2, -6.7, -1}, {length / 2, -5.7, 8}});
  s.boxes.push_back({{-length / 2, -6.7, 6.4}, {length / 2, 7.3, 7.4}});
  return s;
}

/// An empty highway: the ground alone (only z, roll and pitch are observable).
inline Scene empty_plane() { return Scene{}; }

struct SensorModel {
  int beams = 64, columns = 1024;
  double elevation_max_deg = 2.0, elevation_min_deg = -24.8;
  double max_range = 80.0;
  double noise = 0.01;  ///< range noise [m]
};

/// One revolution, clockwise (z up), starting behind the sensor: column c fires at time
/// s = c / columns - 0.5 revolutions (0 facing forward) from the sensor pose pose_at(s)
/// (sensor -> world). Points (x, y, z, intensity) in the sensor frame of their own firing time,
/// as a real spinning sensor reports them. `truth`, when given, receives each point without
/// noise in the sensor frame at s = 0 (x, y, z): what a perfect de-skew gives.
inline std::vector<float> scan(const Scene& all, const SensorModel& sensor,
                               const std::function<Eigen::Isometry3d(double)>& pose_at,
                               std::uint64_t seed = 1, std::vector<float>* truth = nullptr) {
  std::vector<float> out;
  // Only what can be in range (the sensor moves little during a sweep).
  const Eigen::Isometry3d T0 = pose_at(0.0);
  const double reach = sensor.max_range + 30;
  Scene scene;
  scene.ground = all.ground;
  for (const Box& b : all.boxes) {
    const Eigen::Vector3d nearest = T0.translation().cwiseMax(b.lo).cwiseMin(b.hi);
    if ((nearest - T0.translation()).norm() < reach) scene.boxes.push_back(b);
  }
  for (const Pole& p : all.poles)
    if (std::hypot(p.x - T0.translation().x(), p.y - T0.translation().y()) < reach)
      scene.poles.push_back(p);
  const Eigen::Isometry3d T0_inv = T0.inverse();
  std::uint64_t state = seed * 0x9E3779B97F4A7C15ull + 7;
  auto gauss = [&state]() {  // Box-Muller on an LCG
    auto u = [&state]() {
      state = state * 6364136223846793005ull + 1442695040888963407ull;
      return (static_cast<double>(state >> 11) + 0.5) / static_cast<double>(1ull << 53);
    };
    const double a = u(), b = u();
    return std::sqrt(-2 * std::log(a)) * std::cos(2 * 3.14159265358979 * b);
  };
  const double pi = 3.14159265358979;
  for (int c = 0; c < sensor.columns; ++c) {
    const double s = static_cast<double>(c) / sensor.columns - 0.5;
    const double azimuth = -2 * pi * s;  // clockwise: pi (behind) at s = -0.5, 0 at s = 0
    const Eigen::Isometry3d T = pose_at(s);
    for (int b = 0; b < sensor.beams; ++b) {
      const double el =
          (sensor.elevation_max_deg +
           (sensor.elevation_min_deg - sensor.elevation_max_deg) * b / (sensor.beams - 1)) *
          pi / 180;
      const Eigen::Vector3d d_s(std::cos(el) * std::cos(azimuth), std::cos(el) * std::sin(azimuth),
                                std::sin(el));
      const double t = scene.cast(T.translation(), T.linear() * d_s, sensor.max_range);
      if (!std::isfinite(t)) continue;
      const Eigen::Vector3d p = d_s * (t + sensor.noise * gauss());
      out.insert(out.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()),
                             static_cast<float>(p.z()), 0.5f});
      if (truth != nullptr) {
        const Eigen::Vector3d q = T0_inv * (T * (d_s * t));
        truth->insert(truth->end(), {static_cast<float>(q.x()), static_cast<float>(q.y()),
                                     static_cast<float>(q.z())});
      }
    }
  }
  return out;
}

/// A sensor 1.73 m above the ground at (x, y) with heading yaw [rad].
inline Eigen::Isometry3d sensor_pose(double x, double y, double yaw) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, 1.73);
  return T;
}

}  // namespace dslo::refine::test
