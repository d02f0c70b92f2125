#pragma once
// The refinement as dslo::Odometry runs it: one Refiner, and, while it is not yet known whether
// the scans need de-skewing (RefineOptions::deskew_auto), a second one beside it that registers
// the same scans without de-skewing. Whether a scan is already instantaneous (simulated, or
// motion-compensated by the driver) is not in the data's format, and the wrong choice costs
// 5-30x in drift either way (docs/refinement.md, "De-skew: on, off or decided"). The two are
// compared on the moving frames where both registered, by the fraction of their points that lie
// on a map plane (inliers): the right choice builds the more consistent map. After
// deskew_trial_frames such frames the better one goes on alone; the poses stay continuous.
#include <cstddef>
#include <memory>

#include <Eigen/Geometry>

#include "dslo/refine.hpp"
#include "refine/refiner.hpp"

namespace dslo::refine {

class Stage {
 public:
  /// Throws dslo::Error for options out of range. Allocates both refiners when deciding.
  Stage(const RefineOptions& options, int num_threads);

  /// Forget the maps and the motion (the de-skew trial's evidence is kept: the sensor is the
  /// same one).
  void reset();

  /// Refiner::process, on both refiners while deciding; the result is the de-skewing one's until
  /// the decision, then the chosen one's, in one continuous world. Allocates nothing (the
  /// decision frees the refiner it drops).
  RefineResult process(const float* points, std::size_t count, std::size_t stride,
                       const Eigen::Isometry3d& motion, double elapsed,
                       bool is_constant_velocity = false);

  [[nodiscard]] Eigen::Isometry3d constant_velocity(double elapsed) const {
    return active_->constant_velocity(elapsed);
  }
  /// True while both refiners run.
  [[nodiscard]] bool deciding() const noexcept { return raw_ != nullptr; }
  /// Whether the scans are de-skewed (during the trial: the reported poses' refiner does).
  [[nodiscard]] bool deskews() const noexcept { return active_->options().deskew; }

 private:
  RefineOptions options_;
  std::unique_ptr<Refiner> active_;  ///< the refiner whose poses are reported
  std::unique_ptr<Refiner> raw_;     ///< during the trial: the same without de-skewing
  /// active_'s world in the reported one: identity unless the trial switched refiners.
  Eigen::Isometry3d T_report_active_ = Eigen::Isometry3d::Identity();
  double inliers_deskewed_ = 0, inliers_raw_ = 0;  ///< sums of inlier fractions over the trial
  int trial_frames_ = 0;                           ///< moving frames both registered
  int frames_ = 0;                                 ///< frames seen during the trial

  void decide();
};

}  // namespace dslo::refine
