#pragma once
// A deterministic synthetic LiDAR scene for the engine benchmark and the stream tests: points on
// a ground plane, building facades and boxes around a sensor that drives forward 1 m a frame on a
// gentle curve. Sensor frame (Velodyne): x forward, y left, z up [m]; rows x, y, z, intensity.
// Not a physical ray caster (no occlusion): it only has to look like structure to FPS and kNN.
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Geometry>

namespace dslo::bench {

/// KITTI odometry sequence 00 calib.txt Tr (Velodyne -> camera 0).
inline Eigen::Isometry3d kitti_tr_00() {
  Eigen::Matrix4d m;
  m << 4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02,
       -7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02,
       9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01,
       0, 0, 0, 1;
  Eigen::Isometry3d T;
  T.matrix() = m;
  return T;
}

/// Scan of frame t with about `points` returns, stride 4 (x, y, z, intensity).
inline std::vector<float> synthetic_scan(int t, int points, std::uint32_t seed = 1) {
  // World structure: fixed by the seed; the sensor pose moves with t.
  const double yaw = 0.01 * t, x0 = 1.0 * t, y0 = 0.05 * t;
  std::mt19937 rng(seed * 7919u + static_cast<std::uint32_t>(t));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<float> out;
  out.reserve(static_cast<std::size_t>(points) * 4);
  const double c = std::cos(yaw), s = std::sin(yaw);
  auto emit = [&](double wx, double wy, double wz) {
    // world -> sensor: R(yaw)^T (w - p)
    const double dx = wx - x0, dy = wy - y0;
    out.push_back(static_cast<float>(c * dx + s * dy));
    out.push_back(static_cast<float>(-s * dx + c * dy));
    out.push_back(static_cast<float>(wz));
    out.push_back(static_cast<float>(u(rng)));
  };
  for (int i = 0; i < points; ++i) {
    const double pick = u(rng);
    const double along = x0 + (u(rng) * 70.0 - 30.0);  // structure around the sensor
    if (pick < 0.3) {            // ground, z = -1.73 (mostly removed by the ground filter)
      emit(along, y0 + (u(rng) * 60.0 - 30.0), -1.73 + 0.02 * (u(rng) - 0.5));
    } else if (pick < 0.55) {    // left facade, y = 10 with windows as depth steps
      const double z = -1.73 + u(rng) * 10.0;
      const double step = std::fmod(std::floor(along / 3.0), 2.0) * 0.4;
      emit(along, 10.0 + step, z);
    } else if (pick < 0.8) {     // right facade, y = -9
      const double z = -1.73 + u(rng) * 8.0;
      emit(along, -9.0 - 0.3 * std::sin(along), z);
    } else {                     // boxes (parked cars, poles) every 6 m on both sides
      const double cell = std::floor(along / 6.0) * 6.0;
      const double side = std::fmod(std::fabs(cell), 12.0) < 6.0 ? 4.0 : -4.0;
      const double bx = cell + 1.0 + u(rng) * 3.5, by = side + (u(rng) - 0.5) * 1.8, bz = -1.73 + u(rng) * 1.5;
      emit(bx, by, bz);
    }
  }
  return out;
}

}  // namespace dslo::bench
