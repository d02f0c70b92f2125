#pragma once
// dslo::OdometryImpl: one stream's state across frames (docs/network.md "Switches",
// docs/layer_graph.md decisions 9 and 10) and its run state. Internal header: the parity tests
// include it to set the inspection tap; applications use dslo/odometry.hpp only.
#include <array>
#include <cstdint>
#include <memory>

#include "dslo/odometry.hpp"
#include "network/frame.hpp"
#include "network/network.hpp"
#include "network/preprocess.hpp"
#include "odometry/health.hpp"
#include "refine/stage.hpp"

namespace dslo {

class OdometryImpl {
 public:
  OdometryImpl(std::shared_ptr<const Model> model, const Isometry3& T_cam_lidar,
               const OdometryOptions& options);

  FrameResult push(const float* points, std::size_t count, std::size_t stride, double timestamp);
  void reset();

  [[nodiscard]] const OdometryOptions& options() const noexcept { return options_; }
  [[nodiscard]] std::size_t frames_since_reset() const noexcept { return frames_since_reset_; }
  [[nodiscard]] int num_threads() const noexcept { return threads_; }

  /// Inspection hook for the parity tests (network/network.hpp Tap); empty in production.
  network::Tap tap;

 private:
  std::shared_ptr<const Model> model_;
  OdometryOptions options_;
  int threads_ = 1;
  float T_cam_lidar_[12];  ///< (3, 4) row-major, float32 as the preprocessing uses it [m]

  /// What the network keeps of the stream as one view of its scans sees it: view 0 the scans as
  /// given, view 1 (OdometryOptions::mirror_average) the same points mirrored left-right. Both
  /// views accept or reject a frame together, so the slots flip together (newest_, state_).
  struct View {
    std::array<network::FramePyramid, 2> frames;  ///< [newest_] = frame t-1 once one is cached
    std::array<network::PairState, 2> states;     ///< [state_] = the previous pair's (c, E3)
    kernels::Pose prev_pose;  ///< the last accepted pair's level-0 pose in this view (seq. init)
  };

  // Run state, sized at construction; a steady-state push() allocates nothing.
  std::array<View, 2> views_;
  int num_views_ = 1;  ///< 2 with mirror_average (view 1 is then allocated)
  int newest_ = 0;
  int state_ = 0;
  network::Workspace ws_;
  network::PreprocessScratch preprocess_;

  health::DistinctCounter distinct_;
  std::size_t min_points_ = 1;    ///< options_.min_points resolved against the model
  std::size_t min_distinct_ = 1;  ///< min(min_points_, levels[0].points)

  // Stream state. A frame that fails the health check changes only the last three.
  std::size_t frames_since_reset_ = 0;  ///< frames cached since reset (seeds the sampling)
  bool have_prev_pose_ = false;         ///< views_[v].prev_pose is set
  double prev_interval_ =
      0;  ///< the last accepted pair's interval [s] (OdometryOptions::scale_init)
  Isometry3 T_world_ref_ = Isometry3::Identity();  ///< the cached (reference) frame's global pose
  double ref_timestamp_ = 0;                       ///< ... and its timestamp [s]
  Isometry3 motion_ = Isometry3::Identity();  ///< the last accepted one-frame motion (the guess)
  std::size_t gap_ = 1;  ///< frame intervals from the reference to the next frame
  int rejections_ = 0;   ///< pairs failed in a row against the reference
  Isometry3 T_world_last_ = Isometry3::Identity();  ///< the last result's T_world_cur

  // The scan-to-map refinement (OdometryOptions::refine; null when off). It works in the
  // sensor frame; Tr_ is T_cam_lidar with its rotation made orthonormal, so that poses convert
  // between the frames exactly.
  std::unique_ptr<refine::Stage> refiner_;
  Eigen::Isometry3d Tr_ = Eigen::Isometry3d::Identity(), Tr_inv_ = Eigen::Isometry3d::Identity();
  Isometry3 world_prev_ = Isometry3::Identity();         ///< the last reported T_world_cur
  Isometry3 refined_world_ref_ = Isometry3::Identity();  ///< ... of the network's reference
  double refine_timestamp_ = 0;                          ///< the last refined frame's [s]
  bool refine_started_ = false;

  FrameResult& guess(FrameResult& result, FrameStatus status);
  /// [s] from the reference frame to a frame at `timestamp`: the timestamps' difference, or
  /// frame_interval per frame when they do not increase.
  double interval(double timestamp) const;
  bool plausible(const Isometry3& T, double timestamp) const;
  /// The network's part of push(): the paper's method with the health check.
  FrameResult push_network(const float* points, std::size_t count, std::size_t stride,
                           double timestamp);
  /// The refinement after it: `result` gets the refined pose, its report and timing.
  void refine(FrameResult& result, const float* points, std::size_t count, std::size_t stride,
              double timestamp, bool cached);
};

}  // namespace dslo
