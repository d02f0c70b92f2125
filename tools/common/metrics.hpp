#pragma once
// Odometry metrics on trajectories of 4x4 poses T_world_cur (camera-0 frame, KITTI convention).
//
// kitti_metrics() follows the KITTI odometry devkit (evaluate_odometry.cpp, Geiger et al. 2012):
//   - distances along the ground truth: d_0 = 0, d_i = d_{i-1} + |t_i - t_{i-1}|;
//   - first frames 0, 10, 20, ... (step 10); segment lengths 100, 200, ..., 800 m;
//   - for a first frame f and a length L, the last frame is the first index i >= f with
//     d_i > d_f + L (segments that run off the end are skipped);
//   - error pose E = (est_f^-1 est_l)^-1 (gt_f^-1 gt_l); t_err = |t(E)| / L,
//     r_err = acos(clamp((trace(R(E)) - 1) / 2, -1, 1)) / L;
//   - the sequence figures are the plain means over all segments.
// Reported as the DSLO paper does: t_err in %, r_err in deg/100 m (rad/m * 180/pi * 100).
#include <string>
#include <vector>

#include "pose_io.hpp"

namespace dslo::tools {

struct SegmentError {
  std::size_t first_frame = 0;
  std::size_t last_frame = 0;
  double length_m = 0;  ///< nominal segment length L [m]
  double t_err = 0;     ///< translational error / L [m/m]
  double r_err = 0;     ///< rotational error / L [rad/m]
};

struct LengthRow {
  double length_m = 0;
  std::size_t segments = 0;
  double t_err_pct = 0;           ///< mean t_err * 100 [%]
  double r_err_deg_per_100m = 0;  ///< mean r_err * 180/pi * 100 [deg/100 m]
};

struct KittiMetrics {
  double trajectory_length_m = 0;  ///< ground-truth path length [m]
  std::vector<SegmentError> segments;
  std::vector<LengthRow> per_length;  ///< one row per nominal length, even with 0 segments
  double t_err_pct = 0;               ///< RTE: mean over all segments [%]
  double r_err_deg_per_100m = 0;      ///< RRE: mean over all segments [deg/100 m]
  [[nodiscard]] bool has_segments() const noexcept { return !segments.empty(); }
};

struct KittiMetricOptions {
  std::size_t step_size = 10;  ///< every step_size-th frame starts segments
  std::vector<double> lengths_m = {100, 200, 300, 400, 500, 600, 700, 800};
};

/// d_i: ground-truth distance travelled from frame 0 to frame i [m].
std::vector<double> trajectory_distances(const PoseList& gt);

/// The devkit's lastFrameFromSegmentLength: first i >= first with dist[i] > dist[first] + length;
/// -1 when the trajectory ends first.
long last_frame_from_segment_length(const std::vector<double>& dist, std::size_t first,
                                    double length_m);

/// Rotation angle of the rotation part of a pose [rad], the devkit's formula (clamped acos).
double rotation_angle(const Pose& T);

/// The devkit metric. Throws dslo::Error when the two trajectories differ in length.
/// A trajectory too short for any segment gives has_segments() == false (callers decide).
KittiMetrics kitti_metrics(const PoseList& est, const PoseList& gt,
                           const KittiMetricOptions& options = {});

struct AteRpe {
  double ate_rmse_m = 0;             ///< RMSE of positions after the rigid (no scale) alignment [m]
  Pose T_gt_est = Pose::Identity();  ///< the alignment: gt ~= T_gt_est * est (positions)
  double rpe_trans_rmse_m = 0;       ///< frame-to-frame relative translation error, RMSE [m]
  double rpe_rot_rmse_deg = 0;       ///< frame-to-frame relative rotation error, RMSE [deg]
};

/// ATE (Umeyama/Horn alignment without scale) and frame-to-frame RPE.
/// Throws dslo::Error when the lengths differ or fewer than 2 poses are given.
AteRpe ate_rpe(const PoseList& est, const PoseList& gt);

}  // namespace dslo::tools
