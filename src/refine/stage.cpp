#include "refine/stage.hpp"

#include <algorithm>

#include "dslo/error.hpp"
#include "refine/lie.hpp"

namespace dslo::refine {
namespace {

RefineOptions without_deskew(RefineOptions o) {
  o.deskew = false;
  o.deskew_auto = false;
  return o;
}

}  // namespace

Stage::Stage(const RefineOptions& options, int num_threads) : options_(options) {
  if (!(options.deskew_trial_frames >= 1) || !(options.deskew_trial_max_frames >= 1) ||
      !(options.deskew_trial_motion >= 0))
    throw Error(
        "RefineOptions: need deskew_trial_frames >= 1, deskew_trial_max_frames >= 1 and "
        "deskew_trial_motion >= 0");
  active_ = std::make_unique<Refiner>(options, num_threads);
  if (options.deskew && options.deskew_auto)
    raw_ = std::make_unique<Refiner>(without_deskew(options), num_threads);
}

void Stage::reset() {
  active_->reset();
  if (raw_) raw_->reset();
  T_report_active_ = Eigen::Isometry3d::Identity();
}

RefineResult Stage::process(const float* points, std::size_t count, std::size_t stride,
                            const Eigen::Isometry3d& motion, double elapsed,
                            bool is_constant_velocity) {
  RefineResult r = active_->process(points, count, stride, motion, elapsed, is_constant_velocity);
  if (raw_) {
    const RefineResult raw =
        raw_->process(points, count, stride, motion, elapsed, is_constant_velocity);
    // The trial's cost is the frame's.
    r.timings.downsample += raw.timings.downsample;
    r.timings.registration += raw.timings.registration;
    r.timings.map += raw.timings.map;
    r.timings.total += raw.timings.total;
    // Only a moving sensor skews its scans: the frames that moved deskew_trial_motion or more in
    // a revolution (the rotation as a displacement at reference_range) are the evidence.
    const double revolutions = elapsed > 0 ? elapsed : 1.0;
    const double moved = displacement_at(r.T_prev_cur, options_.reference_range) / revolutions;
    if (r.status == RefineStatus::kApplied && raw.status == RefineStatus::kApplied &&
        moved >= options_.deskew_trial_motion) {
      inliers_deskewed_ += inlier_fraction(r.inliers, r.source_points);
      inliers_raw_ += inlier_fraction(raw.inliers, raw.source_points);
      ++trial_frames_;
    }
    ++frames_;
    r.T_world_cur = T_report_active_ * r.T_world_cur;
    r.deskewed = true;
    // After this frame's report: a switch puts the raw refiner's world where this pose is.
    if (trial_frames_ >= options_.deskew_trial_frames ||
        frames_ >= options_.deskew_trial_max_frames)
      decide();
    return r;
  }
  r.T_world_cur = T_report_active_ * r.T_world_cur;
  r.deskewed = active_->options().deskew;
  return r;
}

void Stage::decide() {
  // Too few moving frames (a sensor that stood still for deskew_trial_max_frames): de-skewing
  // stays on, as options_.deskew asked; it changes little at low speed.
  if (trial_frames_ >= options_.deskew_trial_frames && inliers_raw_ > inliers_deskewed_) {
    // The raw refiner goes on: its world is put where the reported poses are.
    T_report_active_ = T_report_active_ * active_->pose() * raw_->pose().inverse();
    active_ = std::move(raw_);
  }
  raw_.reset();
}

}  // namespace dslo::refine
