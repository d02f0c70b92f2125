#pragma once
// A synthetic KITTI-format sequence: a deterministic street scene (flat ground, building
// facades, parked cars, poles) seen by a 64-beam spinning LiDAR (+2 to -24.8 deg elevation)
// that drives along a smooth S-curve. Rays are intersected analytically with every primitive
// in range, so a frame costs milliseconds and needs no dependency.
//
// Frames: the world is z-up (x, y on the ground); the sensor frame is the Velodyne's
// (x forward, y left, z up), mounted 1.73 m above the ground as on the KITTI car. Ground truth
// is written in the camera-0 frame, as KITTI does: P_i = Tr * L_0^-1 * L_i * Tr^-1, with L_i
// the sensor pose in the world and Tr the Velodyne -> camera-0 calibration.
//
// Plausible, not realistic: no motion distortion, no dropouts, no multi-echo. (The simulator
// in python/dslo_sim is the realistic one.)
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "common/pose_io.hpp"
#include "common/scan_sequence.hpp"

namespace dslo::tools {

struct SynthOptions {
  int frames = 20;
  int beams = 64;
  int columns = 1800;  ///< azimuth steps a revolution
  double elevation_max_deg = 2.0;
  double elevation_min_deg = -24.8;
  double rate_hz = 10.0;        ///< scans a second
  double speed_mps = 10.0;      ///< vehicle speed [m/s]
  double max_range_m = 80.0;    ///< no return beyond this [m]
  double range_noise_m = 0.01;  ///< standard deviation of the range noise [m]
  std::uint64_t seed = 1;       ///< scene layout and noise
};

/// The KITTI-like calibration the generator uses: Velodyne -> camera 0 (axis permutation,
/// a small mounting rotation and KITTI's offsets).
Eigen::Isometry3d synthetic_T_cam_lidar();

class SyntheticSequence {
 public:
  /// Builds the path and the scene for `options.frames` frames (throws dslo::Error on bad options).
  explicit SyntheticSequence(const SynthOptions& options);

  [[nodiscard]] int frames() const noexcept { return options_.frames; }
  [[nodiscard]] const SynthOptions& options() const noexcept { return options_; }

  /// Scan of frame i in the sensor frame: 4 floats a point (x, y, z [m], intensity [0, 1]).
  /// `points` is resized; deterministic for a given (options, i).
  void scan(int frame, std::vector<float>& points) const;

  /// T_world_lidar of frame i (z-up world) [m].
  [[nodiscard]] Eigen::Isometry3d T_world_lidar(int frame) const;

  /// Ground truth of frame i in the KITTI convention (camera 0 of frame i in camera 0 of frame 0).
  [[nodiscard]] Pose ground_truth(int frame) const;

  [[nodiscard]] double timestamp(int frame) const { return frame / options_.rate_hz; }
  [[nodiscard]] std::size_t primitive_count() const noexcept {
    return boxes_.size() + poles_.size();
  }

 private:
  struct Box {               // a box standing on the ground, yawed about z
    Eigen::Vector2d center;  ///< [m]
    double yaw = 0, half_length = 0, half_width = 0, height = 0;  ///< [rad], [m]
    float intensity = 0.5f;
  };
  struct Pole {  // a vertical cylinder on the ground
    Eigen::Vector2d center;
    double radius = 0, height = 0;
  };
  struct PathPoint {
    Eigen::Vector2d position;  ///< [m]
    double heading = 0;        ///< [rad], about z
  };

  [[nodiscard]] PathPoint path_at(double arc_length_m) const;
  void build_scene();

  SynthOptions options_;
  std::vector<PathPoint> path_;  ///< sampled every kPathStep metres
  std::vector<Box> boxes_;
  std::vector<Pole> poles_;
};

/// Writes SEQ/velodyne/NNNNNN.bin, SEQ/calib.txt, SEQ/times.txt, SEQ/poses.txt (KITTI) and
/// SEQ/poses_tum.txt (the same ground truth in TUM format, times.txt's timestamps); the scans
/// as .pcd or .ply files with `format`, and in SEQ itself with `plain_layout` (no velodyne/).
void write_synthetic_sequence(const std::string& dir, const SynthOptions& options,
                              ScanFormat format = ScanFormat::kBin, bool plain_layout = false);

}  // namespace dslo::tools
