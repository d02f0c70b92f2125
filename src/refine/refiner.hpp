#pragma once
// dslo::refine::Refiner: the scan-to-map refinement stage (docs/refinement.md). One stream of
// scans in the sensor frame, each with a motion prior (the network's pose, or constant
// velocity); per frame: downsample, de-skew by the prior's motion, register to the local map from
// the prior, check the result, add the scan to the map. Poses are the sensor's in the map's world
// frame (the first scan's sensor frame). Everything is allocated at construction; process()
// allocates nothing. Results do not depend on the thread count.
#include <chrono>
#include <cstddef>
#include <vector>

#include <Eigen/Geometry>

#include "dslo/refine.hpp"
#include "refine/deskew.hpp"
#include "refine/downsample.hpp"
#include "refine/paged_array.hpp"
#include "refine/registration.hpp"
#include "refine/voxel_map.hpp"

namespace dslo::refine {

/// Wall-clock time of each step of one process() [ms].
struct RefineTimings {
  double downsample = 0, deskew = 0, registration = 0, map = 0, total = 0;
};

struct RefineResult {
  RefineStatus status = RefineStatus::kOff;
  Eigen::Isometry3d T_world_cur = Eigen::Isometry3d::Identity();  ///< sensor in the map's world
  Eigen::Isometry3d T_prev_cur = Eigen::Isometry3d::Identity();   ///< sensor in the previous one
  /// prior^-1 * refined: what registration changed (identity for a fallback).
  Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();
  std::size_t points_in_range = 0;  ///< points inside [min_range, max_range]
  int scan_points = 0;              ///< after downsampling at scan_voxel (what joins the map)
  int source_points = 0;            ///< registered (scan_voxel's points at source_voxel)
  int matched = 0;                  ///< source points matched at the last iteration
  int inliers = 0;                  ///< of them within 5 cm of their plane
  bool deskewed = false;            ///< the scan was de-skewed (Stage sets it)
  bool yaw_searched = false;        ///< applied from a start the yaw search turned
  int iterations = 0;               ///< over every attempt
  int attempts =
      0;  ///< registrations run (1; up to 3 when the prior looked wrong, + the yaw search's)
  /// The pose started from constant velocity (the prior chosen, or a retry that passed where
  /// the prior failed).
  bool constant_velocity = false;
  double condition = 0;  ///< of the normal equations (registration.hpp)
  double threshold = 0;  ///< [m] the correspondence threshold the frame used
  int map_voxels = 0;    ///< after the frame
  RefineTimings timings;
};

/// Points within 5 cm of their plane over the registered points (0 when none were registered):
/// what the de-skew decision and the yaw search compare.
[[nodiscard]] inline double inlier_fraction(int inliers, int points) noexcept {
  return points > 0 ? static_cast<double>(inliers) / points : 0.0;
}

class Refiner {
 public:
  /// Throws dslo::Error for options out of range.
  Refiner(const RefineOptions& options, int num_threads);

  /// Forget the map and the motion: the next frame starts a new map.
  void reset();

  /// One scan (count points of stride floats, x y z first, sensor frame [m]). `motion`: the
  /// prior's motion since the previous frame (the sensor of this frame in the previous one's);
  /// `elapsed`: the time since the previous frame in revolutions (1 at the full rate; <= 0 is
  /// taken as 1). For the first frame after a reset, both are ignored. `is_constant_velocity`:
  /// the caller passes constant_velocity() (its network failed), whatever options().prior says.
  RefineResult process(const float* points, std::size_t count, std::size_t stride,
                       const Eigen::Isometry3d& motion, double elapsed,
                       bool is_constant_velocity = false);

  /// The constant-velocity prior for a frame `elapsed` revolutions after the last one: the last
  /// frame-to-frame motion, scaled to the interval (identity before two frames).
  [[nodiscard]] Eigen::Isometry3d constant_velocity(double elapsed) const;

  [[nodiscard]] const RefineOptions& options() const noexcept { return options_; }
  [[nodiscard]] const VoxelMap& map() const noexcept { return map_; }
  [[nodiscard]] const Eigen::Isometry3d& pose() const noexcept { return T_world_last_; }
  [[nodiscard]] double threshold() const noexcept;
  [[nodiscard]] std::size_t memory_bytes() const;

 private:
  RefineOptions options_;
  int threads_ = 1;
  VoxelDownsampler scan_grid_, source_grid_;
  Deskewer deskew_;
  Registration registration_;
  VoxelMap map_;
  /// (capacity, 3) each: the scan, before de-skewing (raw_), the first scan of a map (first_),
  /// the registered points (source_).
  PagedArray<float> scan_, raw_, first_, source_;
  int first_points_ = 0;  ///< first_ waits for the second frame's motion to be de-skewed

  bool started_ = false;
  Eigen::Isometry3d T_world_last_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d last_motion_ = Eigen::Isometry3d::Identity();  ///< per revolution
  bool have_motion_ = false;
  double error2_ = 0;  ///< exponential mean of the squared corrections [m^2]
  /// Exponential mean of constant velocity's squared error on the applied frames, as a
  /// displacement at reference_range over elapsed^1.5 [m^2]: how well constant velocity has been
  /// predicting (the fallback's choice between the prior and constant velocity).
  double cv_error2_ = 0;
  int fallbacks_ = 0;  ///< in a row
  /// The inlier fraction's mean over the applied frames since the map started, and their count
  /// (RefineOptions::min_inlier_ratio).
  double inlier_mean_ = 0;
  int inlier_frames_ = 0;
  Eigen::Vector3d pruned_at_ = Eigen::Vector3d::Zero();

  void add_to_map(const Eigen::Isometry3d& T, int points);
  void forget_inliers() noexcept;
};

}  // namespace dslo::refine
