#include "refine/refiner.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "dslo/error.hpp"
#include "refine/lie.hpp"

namespace dslo {

const char* to_string(RefineStatus s) noexcept {
  switch (s) {
    case RefineStatus::kOff:
      return "off";
    case RefineStatus::kApplied:
      return "applied";
    case RefineStatus::kMapStarted:
      return "map_started";
    case RefineStatus::kMapRestarted:
      return "map_restarted";
    case RefineStatus::kTooFewPoints:
      return "too_few_points";
    case RefineStatus::kTooFewMatches:
      return "too_few_matches";
    case RefineStatus::kDegenerate:
      return "degenerate";
    case RefineStatus::kNotConverged:
      return "not_converged";
    case RefineStatus::kLargeCorrection:
      return "large_correction";
    case RefineStatus::kFewInliers:
      return "few_inliers";
    case RefineStatus::kNonFinite:
      return "non_finite";
  }
  return "unknown";
}

namespace refine {
namespace {

// The starts one frame may register: the prior, constant velocity, the prior at the widest
// threshold, then the yaw search's turned starts (RefineOptions::yaw_search_steps a side).
constexpr int kMaxAttempts = 3 + 2 * 8;

// Most points of a downsampled scan (a 0.5 m grid of a 120 000-point scan has ~30 000).
constexpr int kMaxScanPoints = 1 << 17;

double ms_since(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since)
      .count();
}

// exp(f log M): M scaled to f times its interval.
Eigen::Isometry3d scale_motion(const Eigen::Isometry3d& M, double f) {
  return se3_exp(f * se3_log(M));
}

// How constant velocity's error grows with the interval (in revolutions): as elapsed^1.5. Over
// the 11 KITTI ground-truth trajectories its RMS as a displacement at 30 m, predicting e frames
// from the e before, is 0.128, 0.353, 0.610, 0.900 m for e = 1..4 (docs/refinement.md,
// "Faults"): between the linear growth of a velocity error and the quadratic of an
// acceleration.
double cv_error_scale(double elapsed) { return elapsed * std::sqrt(elapsed); }

void check(const RefineOptions& o) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!(o.min_range >= 0) || !positive(o.max_range) || !(o.max_range > o.min_range))
    throw Error("RefineOptions: need 0 <= min_range < max_range (finite)");
  if (!positive(o.scan_voxel) || !(o.source_voxel >= 0) || !std::isfinite(o.source_voxel) ||
      !positive(o.map_voxel))
    throw Error("RefineOptions: scan_voxel and map_voxel must be > 0, source_voxel >= 0");
  if (!positive(o.scan_period) || !std::isfinite(o.reference_azimuth))
    throw Error("RefineOptions: scan_period must be > 0 and reference_azimuth finite");
  if (!positive(o.map_radius) || o.map_capacity < 16 || o.max_points_per_voxel < 1 ||
      o.min_points_per_voxel < 3 || o.min_points_per_voxel > o.max_points_per_voxel ||
      !positive(o.plane_noise) || !(o.min_plane_spread >= 0) ||
      !std::isfinite(o.min_plane_spread) || !positive(o.max_plane_thickness))
    throw Error(
        "RefineOptions: need map_radius > 0, map_capacity >= 16, 3 <= min_points_per_voxel <= "
        "max_points_per_voxel, plane_noise > 0");
  if (o.max_iterations < 1 || !positive(o.rotation_eps) || !positive(o.translation_eps))
    throw Error("RefineOptions: need max_iterations >= 1, rotation_eps and translation_eps > 0");
  if (!positive(o.min_threshold) || !(o.initial_threshold >= o.min_threshold) ||
      !(o.max_threshold >= o.initial_threshold) || !std::isfinite(o.max_threshold) ||
      !positive(o.reference_range) || !(o.threshold_window >= 1) ||
      !std::isfinite(o.threshold_window))
    throw Error(
        "RefineOptions: need 0 < min_threshold <= initial_threshold <= max_threshold, "
        "reference_range > 0, threshold_window >= 1");
  if (o.min_points < 1 || !(o.min_match_ratio >= 0 && o.min_match_ratio <= 1) ||
      !(o.min_condition >= 0 && o.min_condition < 1) || !positive(o.max_correction) ||
      !positive(o.max_correction_angle) || o.max_fallbacks < 1 || !positive(o.max_acceleration) ||
      !positive(o.max_angular_acceleration) || !(o.prefer_inliers >= 1) ||
      !(o.min_inlier_ratio >= 0 && o.min_inlier_ratio < 1) || o.min_inlier_history < 1 ||
      o.yaw_search_steps < 0 || o.yaw_search_steps > 8 || !positive(o.yaw_search_step) ||
      !(o.yaw_search_step * o.yaw_search_steps < 3.1) ||
      !(o.search_inlier_ratio >= o.min_inlier_ratio && o.search_inlier_ratio <= 1))
    throw Error(
        "RefineOptions: need min_points >= 1, min_match_ratio and min_condition in [0, 1), "
        "max_correction, max_correction_angle and the accelerations > 0, max_fallbacks >= 1, "
        "prefer_inliers >= 1, min_inlier_ratio in [0, 1), min_inlier_history >= 1, "
        "yaw_search_steps in [0, 8], yaw_search_step > 0 (their product < 3.1 rad), "
        "min_inlier_ratio <= search_inlier_ratio <= 1");
}

}  // namespace

Refiner::Refiner(const RefineOptions& options, int num_threads)
    : options_(options), threads_(std::max(num_threads, 1)) {
  check(options_);
  scan_grid_.reserve(kMaxScanPoints);
  source_grid_.reserve(kMaxScanPoints);
  registration_.reserve(kMaxScanPoints);
  VoxelMapOptions map;
  map.voxel = options_.map_voxel;
  map.capacity = options_.map_capacity;
  map.max_points_per_voxel = options_.max_points_per_voxel;
  map.min_points_per_voxel = options_.min_points_per_voxel;
  map.plane_noise = options_.plane_noise;
  map.min_spread = options_.min_plane_spread;
  map.max_thickness = options_.max_plane_thickness;
  map_.allocate(map);
  scan_ = PagedArray<float>(3 * static_cast<std::size_t>(kMaxScanPoints));
  first_ = PagedArray<float>(3 * static_cast<std::size_t>(kMaxScanPoints));
  raw_ = PagedArray<float>(3 * static_cast<std::size_t>(kMaxScanPoints));
  source_ = PagedArray<float>(3 * static_cast<std::size_t>(kMaxScanPoints));
  reset();
}

void Refiner::reset() {
  map_.clear();
  started_ = false;
  T_world_last_ = last_motion_ = Eigen::Isometry3d::Identity();
  have_motion_ = false;
  const double sigma = options_.initial_threshold / 3.0;
  error2_ = sigma * sigma;
  cv_error2_ = sigma * sigma;
  fallbacks_ = 0;
  first_points_ = 0;
  forget_inliers();
  pruned_at_.setZero();
}

void Refiner::forget_inliers() noexcept {
  inlier_mean_ = 0;
  inlier_frames_ = 0;
}

double Refiner::threshold() const noexcept {
  return std::clamp(3.0 * std::sqrt(error2_), options_.min_threshold, options_.max_threshold);
}

std::size_t Refiner::memory_bytes() const {
  // The downsamplers: index (two 16-byte slots and a 4-byte slot number an entry), sums, counts.
  const std::size_t grid = static_cast<std::size_t>(kMaxScanPoints) * (2 * 16 + 4 + 24 + 4);
  return map_.memory_bytes() + 2 * grid +
         (scan_.size() + first_.size() + raw_.size() + source_.size()) * sizeof(float);
}

Eigen::Isometry3d Refiner::constant_velocity(double elapsed) const {
  if (!have_motion_) return Eigen::Isometry3d::Identity();
  return scale_motion(last_motion_, elapsed > 0 && std::isfinite(elapsed) ? elapsed : 1.0);
}

void Refiner::add_to_map(const Eigen::Isometry3d& T, int points) {
  const Eigen::Vector3d position = T.translation();
  if ((position - pruned_at_).norm() > 0.05 * options_.map_radius ||
      map_.size() > map_.capacity() - map_.capacity() / 10) {
    map_.prune(position, options_.map_radius);
    pruned_at_ = position;
  }
  map_.insert(scan_.data(), points, T, threads_);
}

RefineResult Refiner::process(const float* points, std::size_t count, std::size_t stride,
                              const Eigen::Isometry3d& motion_in, double elapsed,
                              bool is_constant_velocity) {
  const auto start = std::chrono::steady_clock::now();
  RefineResult r;
  r.threshold = threshold();
  if (!(elapsed > 0) || !std::isfinite(elapsed)) elapsed = 1.0;
  const bool prior_finite = motion_in.matrix().allFinite() && rotation_angle(motion_in) < 3.1 &&
                            motion_in.translation().norm() < 1e4;
  // The prior's rotation made orthonormal: a chain of float32 quaternion poses drifts from
  // SO(3) by ~1e-7 a frame, and the map's poses must not inherit it.
  Eigen::Isometry3d motion = prior_finite ? motion_in : constant_velocity(elapsed);
  motion.linear() =
      Eigen::Quaterniond(Eigen::Matrix3d(motion.linear())).normalized().toRotationMatrix();

  auto clock = std::chrono::steady_clock::now();
  const int m =
      points == nullptr || stride < 3
          ? 0
          : scan_grid_.downsample(scan_.data(), points, count, stride, options_.scan_voxel,
                                  options_.min_range, options_.max_range);
  r.points_in_range = points == nullptr ? 0 : scan_grid_.points_in_range();
  r.scan_points = m;
  r.timings.downsample = ms_since(clock);

  auto finish = [&](const Eigen::Isometry3d& T) {
    r.T_world_cur = T;
    r.T_prev_cur = T_world_last_.inverse() * T;
    if (started_) {
      last_motion_ = scale_motion(r.T_prev_cur, 1.0 / elapsed);
      have_motion_ = true;
    }
    started_ = true;
    T_world_last_ = T;
    r.map_voxels = map_.size();
    r.timings.total = ms_since(start);
    return r;
  };

  if (!started_) {
    if (m < options_.min_points) {
      r.status = RefineStatus::kTooFewPoints;  // no map yet: the next frame tries again
      r.T_world_cur = T_world_last_;
      r.timings.total = ms_since(start);
      return r;
    }
    clock = std::chrono::steady_clock::now();
    add_to_map(Eigen::Isometry3d::Identity(), m);
    r.timings.map = ms_since(clock);
    // Its motion is not known yet: the next frame's prior de-skews it and rebuilds the map.
    std::copy(scan_.begin(), scan_.begin() + 3 * m, first_.begin());
    first_points_ = options_.deskew ? m : 0;
    r.status = RefineStatus::kMapStarted;
    return finish(Eigen::Isometry3d::Identity());
  }
  if (first_points_ > 0 && prior_finite) {
    clock = std::chrono::steady_clock::now();
    std::copy(first_.begin(), first_.begin() + 3 * first_points_, source_.begin());
    deskew_.set_motion(scale_motion(motion, 1.0 / elapsed), options_.clockwise,
                       options_.reference_azimuth);
    deskew_.apply(source_.data(), first_points_);
    map_.clear();
    map_.insert(source_.data(), first_points_, T_world_last_, threads_);
    r.timings.deskew = ms_since(clock);
  }
  first_points_ = 0;

  const Eigen::Isometry3d prior = T_world_last_ * motion;
  const bool given_is_cv =
      options_.prior == RefinePrior::kConstantVelocity || is_constant_velocity || !prior_finite;
  const Eigen::Isometry3d cv = constant_velocity(elapsed);
  const Eigen::Isometry3d cv_vs_prior = motion.inverse() * cv;
  // The prior departs from the recent motion by more than the vehicle can accelerate over the
  // interval (a network failing on this scan, or over a gap): constant velocity goes first.
  const double dt = elapsed * options_.scan_period;
  const bool implausible =
      !given_is_cv && have_motion_ &&
      (cv_vs_prior.translation().norm() > 0.5 * options_.max_acceleration * dt * dt ||
       rotation_angle(cv_vs_prior) > 0.5 * options_.max_angular_acceleration * dt * dt);
  // A frame no start registered keeps the prior's pose only while the prior and constant
  // velocity agree within their recent errors (3 sigma: the threshold, which tracks the prior's
  // corrections, and constant velocity's own, tracked per elapsed^1.5). Farther apart, one of
  // them is off, and the one that saw this scan is the suspect: registration failed on it, and
  // the network may have too (a scene unlike any it was trained on).
  const double cv_sigma = std::sqrt(cv_error2_) * cv_error_scale(elapsed);
  const bool prior_departs = !given_is_cv && have_motion_ &&
                             displacement_at(cv_vs_prior, options_.reference_range) >
                                 std::hypot(r.threshold, 3.0 * cv_sigma);
  auto fallback = [&](RefineStatus status) {
    r.status = status;
    const bool use_cv = implausible || prior_departs;
    Eigen::Isometry3d pose = use_cv ? T_world_last_ * cv : prior;
    r.constant_velocity = given_is_cv || use_cv;
    if (++fallbacks_ >= options_.max_fallbacks && m >= options_.min_points) {
      // The map has not matched for a while (or its matches were not trusted): restart it here.
      clock = std::chrono::steady_clock::now();
      map_.clear();
      forget_inliers();  // a new map: its scans' fractions are not comparable with the old one's
      add_to_map(pose, m);
      r.timings.map = ms_since(clock);
      r.status = RefineStatus::kMapRestarted;
      fallbacks_ = 0;
    }
    return finish(pose);
  };
  if (m < options_.min_points) return fallback(RefineStatus::kTooFewPoints);

  std::copy(scan_.begin(), scan_.begin() + 3 * m, raw_.begin());
  // Attempts: the prior at the adaptive threshold; constant velocity at the widest, when it
  // differs from the prior by more than the smallest threshold; the prior again at the widest.
  // An implausible prior swaps the first two. The first that passes every check is taken, except
  // that when the first passes and constant velocity differs by more than the threshold, the
  // second is tried too, and the two compared (below): a network that failed on this scan can
  // lead the registration into a wrong minimum that passes the checks. A degenerate or
  // non-finite result is not retried: the geometry, not the start, is at fault.
  struct Attempt {
    Eigen::Isometry3d motion;
    double threshold;
    bool constant_velocity;
    Eigen::Isometry3d origin;  // the start the correction is measured from (motion, unturned)
  };
  Attempt attempts[kMaxAttempts];
  int count_attempts = 0;
  attempts[count_attempts++] = {motion, r.threshold, given_is_cv, motion};
  // How far constant velocity starts from the prior, as a displacement at reference_range.
  const double cv_distance =
      !given_is_cv && have_motion_ ? displacement_at(cv_vs_prior, options_.reference_range) : 0.0;
  // Farther than the threshold: both are registered even when the prior passes (compared
  // below). Farther than the smallest threshold: constant velocity is a retry when the prior
  // fails (a prior off by most of the threshold need not converge, or may slide into a wrong
  // minimum at the widest threshold, where constant velocity starts close to the truth).
  const bool cv_differs = cv_distance > r.threshold;
  const bool cv_retry = cv_distance > options_.min_threshold;
  if (cv_retry) attempts[count_attempts++] = {cv, options_.max_threshold, true, cv};
  if (implausible && cv_retry) std::swap(attempts[0], attempts[1]);
  if (r.threshold < options_.max_threshold)
    attempts[count_attempts++] = {motion, options_.max_threshold, given_is_cv, motion};

  struct Outcome {
    RegistrationResult reg;
    RefineStatus status = RefineStatus::kOff;
    Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();
    double angle = 0;
    int source_points = 0;
  };
  int prepared = -1;  // the attempt scan_ is de-skewed for
  auto prepare = [&](int a) {
    if (prepared == a) return;
    const auto t0 = std::chrono::steady_clock::now();
    if (prepared >= 0) std::copy(raw_.begin(), raw_.begin() + 3 * m, scan_.begin());
    if (options_.deskew) {
      deskew_.set_motion(scale_motion(attempts[a].motion, 1.0 / elapsed), options_.clockwise,
                         options_.reference_azimuth);
      deskew_.apply(scan_.data(), m);
    }
    prepared = a;
    r.timings.deskew += ms_since(t0);
  };
  auto run = [&](int a) {
    const Attempt& attempt = attempts[a];
    prepare(a);
    const auto t0 = std::chrono::steady_clock::now();
    const float* source = scan_.data();
    int n = m;
    if (options_.source_voxel > options_.scan_voxel) {
      n = source_grid_.downsample(source_.data(), scan_.data(), static_cast<std::size_t>(m), 3,
                                  options_.source_voxel, 0.0, std::numeric_limits<double>::max());
      source = source_.data();
    }
    r.source_points = n;
    RegistrationParams params;
    params.max_iterations = options_.max_iterations;
    params.rotation_eps = options_.rotation_eps;
    params.translation_eps = options_.translation_eps;
    params.gate = attempt.threshold;
    params.kernel = attempt.threshold / 3.0;
    params.num_threads = threads_;
    const Eigen::Isometry3d start_pose = T_world_last_ * attempt.motion;
    Outcome o;
    o.reg = registration_.run(map_, source, n, start_pose, params);
    r.timings.registration += ms_since(t0);
    r.iterations += o.reg.iterations;
    r.attempts += 1;
    o.correction = (T_world_last_ * attempt.origin).inverse() * o.reg.T;
    o.angle = rotation_angle(o.correction);
    const RegistrationResult& reg = o.reg;
    o.status = RefineStatus::kApplied;
    if (!reg.finite || !reg.T.matrix().allFinite() || !std::isfinite(o.angle))
      o.status = RefineStatus::kNonFinite;
    else if (reg.matched < std::max(6.0, options_.min_match_ratio * n))
      o.status = RefineStatus::kTooFewMatches;
    else if (reg.condition < options_.min_condition)
      o.status = RefineStatus::kDegenerate;
    else if (!reg.converged && (reg.last_rotation > 10 * options_.rotation_eps ||
                                reg.last_translation > 10 * options_.translation_eps))
      o.status = RefineStatus::kNotConverged;
    else if (o.correction.translation().norm() > options_.max_correction ||
             o.angle > options_.max_correction_angle)
      o.status = RefineStatus::kLargeCorrection;
    else if (inlier_frames_ >= options_.min_inlier_history &&
             inlier_fraction(reg.inliers, n) < options_.min_inlier_ratio * inlier_mean_)
      o.status = RefineStatus::kFewInliers;
    o.source_points = n;
    return o;
  };

  // Applied: the start's error feeds the threshold, the scan joins the map at the refined pose.
  auto apply = [&](const Outcome& o, int chosen) {
    prepare(chosen);
    r.matched = o.reg.matched;
    r.inliers = o.reg.inliers;
    r.condition = o.reg.condition;
    const double error = displacement_at(o.correction, options_.reference_range);
    error2_ += (error * error - error2_) / options_.threshold_window;
    if (have_motion_) {
      const double cv_error = displacement_at(cv.inverse() * T_world_last_.inverse() * o.reg.T,
                                              options_.reference_range) /
                              cv_error_scale(elapsed);
      cv_error2_ += (cv_error * cv_error - cv_error2_) / options_.threshold_window;
    }
    // The inliers' mean: a plain mean over the map's first frames, then exponential.
    ++inlier_frames_;
    inlier_mean_ += (inlier_fraction(o.reg.inliers, o.source_points) - inlier_mean_) /
                    std::min(static_cast<double>(inlier_frames_), options_.threshold_window);
    fallbacks_ = 0;
    r.correction = o.correction;
    r.constant_velocity = attempts[chosen].constant_velocity;
    r.status = RefineStatus::kApplied;
    clock = std::chrono::steady_clock::now();
    add_to_map(o.reg.T, m);
    r.timings.map = ms_since(clock);
    return finish(o.reg.T);
  };

  // The yaw search: the first start turned about the sensor's z axis (vertical for a spinning
  // sensor mounted upright) by +-1 .. yaw_search_steps times yaw_search_step, each registered at
  // the widest threshold; the one with the most inliers that passes every check, or -1. A prior a
  // few degrees off in yaw (a turn across dropped frames) starts outside the basin of the right
  // minimum; the correction, measured from the unturned start, stays bounded by
  // max_correction_angle.
  auto yaw_search = [&]() {
    const Attempt first = attempts[0];
    int best = -1;
    Outcome best_outcome;
    for (int k = 0; k < 2 * options_.yaw_search_steps && count_attempts < kMaxAttempts; ++k) {
      const double yaw = (k / 2 + 1) * options_.yaw_search_step * (k % 2 == 0 ? 1.0 : -1.0);
      attempts[count_attempts] = {first.origin * Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()),
                                  options_.max_threshold, first.constant_velocity, first.origin};
      Outcome o = run(count_attempts);
      if (o.status == RefineStatus::kApplied &&
          (best < 0 || o.reg.inliers > best_outcome.reg.inliers)) {
        best = count_attempts;
        best_outcome = o;
      }
      ++count_attempts;
    }
    return std::pair<int, Outcome>(best, best_outcome);
  };
  // A registration that passed with fewer inliers than search_inlier_ratio of the recent mean
  // may sit in a wrong minimum: the yaw search runs, and a turned start with clearly more
  // inliers (prefer_inliers) replaces it.
  auto suspicious = [&](const Outcome& o) {
    return options_.yaw_search_steps > 0 && inlier_frames_ >= options_.min_inlier_history &&
           inlier_fraction(o.reg.inliers, o.source_points) <
               options_.search_inlier_ratio * inlier_mean_;
  };

  RefineStatus first_status = RefineStatus::kOff;
  bool retryable = true;  // every failure so far one the start could explain
  for (int a = 0; a < count_attempts; ++a) {
    Outcome o = run(a);
    if (o.status != RefineStatus::kApplied) {
      if (a == 0) first_status = o.status;
      if (o.status == RefineStatus::kDegenerate || o.status == RefineStatus::kNonFinite) {
        retryable = false;
        break;
      }
      continue;
    }
    int chosen = a;
    if (a == 0 && cv_differs) {
      // Two starts that disagree, both registered. Periodic structure (a row of facades) can
      // hold a wrong minimum that matches as well as the right one: the start that needed a
      // correction within the threshold wins; when both or neither did, the one that matches
      // clearly more.
      Outcome alt = run(1);
      auto close = [&](const Outcome& x) {
        return displacement_at(x.correction, options_.reference_range) <= r.threshold;
      };
      if (alt.status == RefineStatus::kApplied &&
          (close(alt) != close(o) ? close(alt)
                                  : alt.reg.inliers > options_.prefer_inliers * o.reg.inliers)) {
        o = alt;
        chosen = 1;
      }
    }
    if (suspicious(o)) {
      const auto [turned, turned_outcome] = yaw_search();
      if (turned >= 0 && turned_outcome.reg.inliers > options_.prefer_inliers * o.reg.inliers) {
        o = turned_outcome;
        chosen = turned;
        r.yaw_searched = true;
      }
    }
    return apply(o, chosen);
  }
  if (retryable && options_.yaw_search_steps > 0) {
    const auto [best, best_outcome] = yaw_search();
    if (best >= 0) {
      r.yaw_searched = true;
      return apply(best_outcome, best);
    }
  }
  // Every attempt failed: the prior's pose, the first attempt's verdict; the map is unchanged
  // (the scan, de-skewed by the prior, restarts it after max_fallbacks such frames).
  prepare(0);
  return fallback(first_status);
}

}  // namespace refine
}  // namespace dslo
