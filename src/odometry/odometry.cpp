#include "dslo/odometry.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>

#include <omp.h>

#include "dslo/error.hpp"
#include "model/model_impl.hpp"
#include "odometry/odometry_impl.hpp"
#include "refine/lie.hpp"

namespace dslo {
namespace {

double ms_since(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since)
      .count();
}

// Decision 10: the 4x4 of (q, t), widened to double, rotation by the layer graph's formula.
Isometry3 to_isometry(const kernels::Pose& pose) {
  const double w = pose.q.w, x = pose.q.x, y = pose.q.y, z = pose.q.z;
  const double xx = x * x, yy = y * y, zz = z * z, xy = x * y, xz = x * z, yz = y * z, wx = w * x,
               wy = w * y, wz = w * z;
  Eigen::Matrix3d R;
  // clang-format off
  R << 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
       2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
       2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy);
  // clang-format on
  Isometry3 T = Isometry3::Identity();
  T.linear() = R;
  T.translation() = Eigen::Vector3d(pose.t[0], pose.t[1], pose.t[2]);
  return T;
}

std::string number(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", v);
  return text;
}

void check_T_cam_lidar(const Isometry3& T) {
  // Preprocessing uses Tr in float32 (docs/layer_graph.md A1): a value finite as a double but
  // not as a float (1e300) would turn every point into inf or NaN and every frame empty.
  const Eigen::Matrix4d& M = T.matrix();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      if (!std::isfinite(static_cast<float>(M(r, c))))
        throw Error("Odometry: T_cam_lidar(" + std::to_string(r) + ", " + std::to_string(c) +
                    ") = " + number(M(r, c)) + " is not finite in float32");
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= 1e-3))
    throw Error(
        "Odometry: T_cam_lidar's 3x3 part is not a rotation (R^T R differs from I by "
        "more than 1e-3)");
  if (!(M.topRightCorner<3, 1>().norm() <= 1000.0))
    throw Error("Odometry: T_cam_lidar's translation is " +
                number(M.topRightCorner<3, 1>().norm()) +
                " m long, beyond 1000 m (not a sensor mounting)");
}

void check_options(const OdometryOptions& o) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(o.max_speed) || !positive(o.max_turn_rate) || !positive(o.frame_interval))
    throw Error("Odometry: max_speed, max_turn_rate and frame_interval must be finite and > 0");
  if (o.min_points < 0) throw Error("Odometry: min_points must be >= 0");
  if (!(o.min_extent >= 0) || !positive(o.max_coordinate))
    throw Error("Odometry: min_extent must be >= 0 and max_coordinate finite and > 0");
  if (o.max_rejections < 1) throw Error("Odometry: max_rejections must be >= 1");
}

}  // namespace

const char* to_string(FrameStatus s) noexcept {
  switch (s) {
    case FrameStatus::kOk:
      return "ok";
    case FrameStatus::kFirstFrame:
      return "first_frame";
    case FrameStatus::kEmptyFrame:
      return "empty_frame";
    case FrameStatus::kInvalidInput:
      return "invalid_input";
    case FrameStatus::kTooFewPoints:
      return "too_few_points";
    case FrameStatus::kDegenerate:
      return "degenerate";
    case FrameStatus::kNonFinite:
      return "non_finite";
    case FrameStatus::kImplausibleMotion:
      return "implausible_motion";
    case FrameStatus::kRefineFallback:
      return "refine_fallback";
  }
  return "unknown";
}

OdometryImpl::OdometryImpl(std::shared_ptr<const Model> model, const Isometry3& T_cam_lidar,
                           const OdometryOptions& options)
    : model_(std::move(model)), options_(options) {
  if (!model_) throw Error("Odometry: null model");
  check_T_cam_lidar(T_cam_lidar);
  check_options(options_);
  // omp_get_max_threads() is read, never set: the thread count travels as an explicit argument.
  threads_ = options_.num_threads > 0 ? options_.num_threads : omp_get_max_threads();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      T_cam_lidar_[4 * r + c] = static_cast<float>(T_cam_lidar.matrix()(r, c));
  const ModelConfig& config = model_->config();
  const auto level0 = static_cast<std::size_t>(config.levels[0].points);
  min_points_ = options_.min_points > 0 ? static_cast<std::size_t>(options_.min_points) : level0;
  min_distinct_ = std::min(min_points_, level0);  // what FPS of level 0 needs, at most
  distinct_.reserve(min_distinct_);
  num_views_ = options_.mirror_average ? 2 : 1;
  for (int v = 0; v < num_views_; ++v) {
    for (auto& f : views_[static_cast<std::size_t>(v)].frames) f.allocate(config);
    for (auto& s : views_[static_cast<std::size_t>(v)].states) s.allocate(config);
  }
  ws_.allocate(config, model_->impl().weights(), threads_);
  if (options_.refine.enabled) {
    Tr_ = T_cam_lidar;
    Tr_.linear() =
        Eigen::Quaterniond(Eigen::Matrix3d(T_cam_lidar.linear())).normalized().toRotationMatrix();
    Tr_inv_ = Tr_.inverse();
    refiner_ = std::make_unique<refine::Stage>(options_.refine, threads_);  // throws dslo::Error
  }
  reset();
}

void OdometryImpl::reset() {
  frames_since_reset_ = 0;
  have_prev_pose_ = false;
  prev_interval_ = 0;
  T_world_ref_ = T_world_last_ = motion_ = Isometry3::Identity();
  ref_timestamp_ = 0;
  gap_ = 1;
  rejections_ = 0;
  for (View& view : views_) {
    for (auto& f : view.frames) f.valid = false;
    for (auto& s : view.states) s.valid = false;
    view.prev_pose = kernels::Pose{};
  }
  if (refiner_) refiner_->reset();
  world_prev_ = refined_world_ref_ = Isometry3::Identity();
  refine_timestamp_ = 0;
  refine_started_ = false;
}

// A frame that failed a check: the constant-velocity guess, and one more frame interval to the
// reference. Nothing else of the stream changes.
FrameResult& OdometryImpl::guess(FrameResult& result, FrameStatus status) {
  result.status = status;
  result.T_prev_cur = motion_;
  result.T_world_cur = T_world_last_ = T_world_last_ * motion_;
  ++gap_;
  return result;
}

double OdometryImpl::interval(double timestamp) const {
  return timestamp > ref_timestamp_ ? timestamp - ref_timestamp_
                                    : options_.frame_interval * static_cast<double>(gap_);
}

bool OdometryImpl::plausible(const Isometry3& T, double timestamp) const {
  const double dt = interval(timestamp);
  const Eigen::Matrix4d& M = T.matrix();
  const double cos_angle = (M(0, 0) + M(1, 1) + M(2, 2) - 1) / 2;  // the trace of R
  const double angle = std::acos(std::clamp(cos_angle, -1.0, 1.0));
  return T.translation().norm() <= options_.max_speed * dt && angle <= options_.max_turn_rate * dt;
}

FrameResult OdometryImpl::push(const float* points, std::size_t count, std::size_t stride,
                               double timestamp) {
  if (!refiner_) return push_network(points, count, stride, timestamp);
  if (options_.refine.prior == RefinePrior::kConstantVelocity) {
    // The network is not run: the refinement alone, from constant velocity.
    FrameResult result;
    result.timestamp = timestamp;
    result.points_in = count;
    if ((points == nullptr && count > 0) || stride < 3 || !std::isfinite(timestamp)) {
      result.status = FrameStatus::kInvalidInput;
      return result;
    }
    refine(result, points, count, stride, timestamp, false);
    const RefineStatus s = result.refine.status;
    result.status = s == RefineStatus::kMapStarted ? FrameStatus::kFirstFrame
                    : s == RefineStatus::kApplied  ? FrameStatus::kOk
                                                   : FrameStatus::kRefineFallback;
    result.timings.total = result.timings.refine;
    return result;
  }
  const std::size_t cached_before = frames_since_reset_;
  FrameResult result = push_network(points, count, stride, timestamp);
  if (result.status == FrameStatus::kInvalidInput) return result;
  refine(result, points, count, stride, timestamp, frames_since_reset_ != cached_before);
  result.timings.total += result.timings.refine;
  return result;
}

void OdometryImpl::refine(FrameResult& result, const float* points, std::size_t count,
                          std::size_t stride, double timestamp, bool cached) {
  const auto start = std::chrono::steady_clock::now();
  const bool network = options_.refine.prior == RefinePrior::kNetwork;
  // The time since the last refined frame, in revolutions (a frame when the stamps do not grow).
  double elapsed = 1.0;
  if (refine_started_ && timestamp > refine_timestamp_)
    elapsed = (timestamp - refine_timestamp_) / options_.refine.scan_period;
  // The prior: the network's pose of this frame in its reference frame (the last one it
  // accepted), put on that frame's refined pose, as a motion since the last reported pose;
  // constant velocity (the refined poses') when the network failed its health check.
  const bool network_ok = network && result.status == FrameStatus::kOk;
  const Eigen::Isometry3d motion =
      network_ok ? Eigen::Isometry3d(Tr_inv_ *
                                     Eigen::Isometry3d(world_prev_.inverse() * refined_world_ref_ *
                                                       result.T_prev_cur) *
                                     Tr_)
                 : refiner_->constant_velocity(elapsed);
  const refine::RefineResult r =
      refiner_->process(points, count, stride, motion, elapsed, !network_ok);
  refine_started_ = refine_started_ || r.status == RefineStatus::kMapStarted;
  if (refine_started_) refine_timestamp_ = timestamp;

  // The first frame of a map is the origin, exactly (as the network's first frame is).
  const Isometry3 world = r.status == RefineStatus::kMapStarted
                              ? Isometry3(Isometry3::Identity())
                              : Isometry3(Tr_ * r.T_world_cur * Tr_inv_);
  if (network && cached && options_.refine.seed_network && result.status == FrameStatus::kOk &&
      r.status == RefineStatus::kApplied) {
    // The next pair starts from the refined pose of this pair (its reference to this frame),
    // in every view (the mirrored view from its mirror).
    const Isometry3 T = refined_world_ref_.inverse() * world;
    Eigen::Quaterniond q(Eigen::Matrix3d(T.linear()));
    if (q.w() < 0) q.coeffs() = -q.coeffs();  // w >= 0, as the training labels
    kernels::Pose& seeded = views_[0].prev_pose;
    seeded.q = kernels::Quaternion{static_cast<float>(q.w()), static_cast<float>(q.x()),
                                   static_cast<float>(q.y()), static_cast<float>(q.z())};
    for (int i = 0; i < 3; ++i) seeded.t[i] = static_cast<float>(T.translation()(i));
    views_[1].prev_pose = kernels::mirror_pose(seeded);
  }
  if (cached) refined_world_ref_ = world;
  result.T_prev_cur = world_prev_.inverse() * world;
  result.T_world_cur = world_prev_ = world;
  RefineReport& report = result.refine;
  report.status = r.status;
  report.constant_velocity = r.constant_velocity;
  report.scan_points = r.scan_points;
  report.source_points = r.source_points;
  report.matched = r.matched;
  report.inliers = r.inliers;
  report.iterations = r.iterations;
  report.condition = r.condition;
  report.threshold = r.threshold;
  report.correction = r.correction.translation().norm();
  report.correction_angle = refine::rotation_angle(r.correction);
  report.map_voxels = r.map_voxels;
  report.deskewed = r.deskewed;
  report.yaw_searched = r.yaw_searched;
  result.timings.refine = ms_since(start);
}

FrameResult OdometryImpl::push_network(const float* points, std::size_t count, std::size_t stride,
                                       double timestamp) {
  const auto start = std::chrono::steady_clock::now();
  FrameResult result;
  result.timestamp = timestamp;
  result.points_in = count;
  // Bad input: a status, and the stream's state untouched.
  if ((points == nullptr && count > 0) || stride < 3 || !std::isfinite(timestamp)) {
    result.status = FrameStatus::kInvalidInput;
    return result;
  }
  const ModelConfig& config = model_->config();
  const network::NetworkWeights& weights = model_->impl().weights();
  const network::Tap* hook = tap ? &tap : nullptr;  // null unless a test set one

  // docs/network.md "Preprocessing", into the slot of the frame that is not cached.
  const auto slot_cur = static_cast<std::size_t>(1 - newest_);
  const auto slot_prev = static_cast<std::size_t>(newest_);
  network::FramePyramid& cur = views_[0].frames[slot_cur];
  network::FramePyramid& prev = views_[0].frames[slot_prev];
  auto clock = std::chrono::steady_clock::now();
  const std::size_t kept =
      count == 0 ? 0
                 : network::preprocess(cur.points.data(), points, count, stride, T_cam_lidar_,
                                       config, frames_since_reset_, preprocess_);
  result.points_kept = kept;
  result.timings.preprocess = ms_since(clock);
  auto done = [&](FrameStatus status) -> FrameResult {
    guess(result, status);
    result.timings.total = ms_since(start);
    return result;
  };
  // Frame health, the frame's own part (include/dslo/odometry.hpp "Frame health"): before the
  // pyramid, so a frame that fails costs little. The mirror changes none of these figures.
  if (kept == 0) return done(FrameStatus::kEmptyFrame);
  if (kept < min_points_) return done(FrameStatus::kTooFewPoints);
  const auto n_sampled = static_cast<std::size_t>(config.num_points);
  const health::Spread spread = health::spread(cur.points.data(), n_sampled);
  if (!(static_cast<double>(spread.extent) >= options_.min_extent) ||
      !(static_cast<double>(spread.max_abs) <= options_.max_coordinate) ||
      distinct_.count(cur.points.data(), n_sampled, min_distinct_) < min_distinct_)
    return done(FrameStatus::kDegenerate);
  if (hook != nullptr) (*hook)("preprocessed", cur.points.data(), nullptr, config.num_points, 3);
  // The mirrored view's points: the same sample, x -> -x. FPS, kNN and ball queries see the
  // same distances, so they pick the same indices; only the features differ.
  if (num_views_ == 2)
    kernels::mirror_points(views_[1].frames[slot_cur].points.data(), cur.points.data(),
                           config.num_points);

  // The pair's initial pose (before the pyramid: with sequential initialisation level 3 can
  // then run inside the pyramid's region, network::Level3Job).
  const bool first = !prev.valid;
  const bool sequential = !first && options_.sequential_init && have_prev_pose_;
  const double pair_interval = first ? 0.0 : interval(timestamp);
  double init_ratio = 1.0;
  InitSource init_source = sequential ? InitSource::kSequential : InitSource::kCoarse;
  if (sequential && options_.scale_init && prev_interval_ > 0) {
    const double ratio = pair_interval / prev_interval_;
    if (ratio > 1.25 || ratio < 0.8) {
      init_ratio = std::clamp(ratio, 0.125, 8.0);
      init_source = InitSource::kSequentialScaled;
    }
  }
  // Level 3 beside the source's neighbour tables: it needs the reference built before this
  // frame (pyramid reuse) and a given initial pose (the coarse estimate reads those tables).
  const bool level3_in_pyramid = sequential && options_.reuse_pyramid;
  std::array<kernels::Pose, 2> pose;  // each view's level-0 pose of the pair

  // Each view in turn: the point feature pyramid of frame t (spatial reuse: it serves as the
  // reference of the next pair), then the pair. One view after the other, because they share
  // the workspace and level 3 (network::Level3Job) leaves E3 and M3 there for run_levels(). A
  // view whose features are not finite fails the frame: never cached, it would poison every
  // later pair.
  bool states_finite = true;
  for (std::size_t v = 0; v < static_cast<std::size_t>(num_views_); ++v) {
    View& view = views_[v];
    const network::Tap* view_hook = v == 0 ? hook : nullptr;
    network::FramePyramid& frame = view.frames[slot_cur];
    network::FramePyramid& reference = view.frames[slot_prev];
    const network::PairState* state_in =
        options_.temporal ? &view.states[static_cast<std::size_t>(state_)] : nullptr;
    network::PairState& state_out = view.states[static_cast<std::size_t>(1 - state_)];
    const kernels::Pose init = init_source == InitSource::kSequentialScaled
                                   ? kernels::scale_motion(view.prev_pose, init_ratio)
                                   : view.prev_pose;
    network::Level3Job level3;
    if (level3_in_pyramid) {
      level3.reference = &reference;
      level3.init = init;
      level3.state_in = state_in;
      level3.relay = options_.relay;
      level3.state_out = &state_out;
    }
    clock = std::chrono::steady_clock::now();
    network::build_pyramid(frame, weights, config, /*source_neighbourhoods=*/!first, ws_, view_hook,
                           level3_in_pyramid ? &level3 : nullptr);
    if (!first && !options_.reuse_pyramid)
      network::build_pyramid(reference, weights, config, /*source_neighbourhoods=*/false, ws_,
                             nullptr);
    result.timings.pyramid += ms_since(clock);
    for (std::size_t l = 0; l < 4; ++l)
      if (!health::all_finite(frame.feat[l].data(), frame.feat[l].size()))
        return done(FrameStatus::kNonFinite);
    if (first) continue;

    network::PairTimings pair_timings;
    if (level3_in_pyramid) {
      pair_timings.level3 = level3.ms;
      pose[v] = network::run_levels(frame, reference, level3.pose, weights, config, ws_,
                                    pair_timings, view_hook);
    } else {
      pose[v] = network::run_pair(frame, reference, sequential ? &init : nullptr, state_in,
                                  options_.relay, weights, config, state_out, ws_, pair_timings,
                                  view_hook);
    }
    result.timings.coarse += pair_timings.coarse;
    result.timings.level3 += pair_timings.level3;
    result.timings.level2 += pair_timings.level2;
    result.timings.level1 += pair_timings.level1;
    result.timings.level0 += pair_timings.level0;
    states_finite = states_finite &&
                    health::all_finite(state_out.cell.data(), state_out.cell.size()) &&
                    health::all_finite(state_out.hidden.data(), state_out.hidden.size());
  }

  if (first) {
    // First frame after a reset: it only fills the cache; P_0 = I.
    result.status = FrameStatus::kFirstFrame;
    T_world_ref_ = T_world_last_ = Isometry3::Identity();
  } else {
    result.init = init_source;
    // With the mirrored view: the average of the pose and the mirrored view's pose mapped back,
    // so that a left-right bias of the weights cancels (OdometryOptions::mirror_average).
    const kernels::Pose estimate =
        num_views_ == 2 ? kernels::pose_midpoint(pose[0], kernels::mirror_pose(pose[1])) : pose[0];

    // Frame health, the pair's part: the pose and the states that would seed the next pair.
    const Isometry3 T = to_isometry(estimate);
    FrameStatus verdict = FrameStatus::kOk;
    if (!T.matrix().allFinite() || !states_finite)
      verdict = FrameStatus::kNonFinite;
    else if (!plausible(T, timestamp))
      verdict = FrameStatus::kImplausibleMotion;
    if (verdict != FrameStatus::kOk) {
      if (++rejections_ < options_.max_rejections) return done(verdict);
      // The reference has failed max_rejections pairs in a row: restart from this frame (its
      // own checks passed), keeping the global pose of the guess.
      done(verdict);
      T_world_ref_ = T_world_last_;
      ref_timestamp_ = timestamp;
      gap_ = 1;
      rejections_ = 0;
      have_prev_pose_ = false;
      for (View& view : views_) view.states[static_cast<std::size_t>(state_)].valid = false;
      newest_ = 1 - newest_;
      ++frames_since_reset_;
      return result;
    }
    state_ = 1 - state_;
    // Each view goes on from its own estimate: two streams that see the scans as given and
    // mirrored, averaged frame by frame (what models/MODEL_CARD.md measured).
    for (std::size_t v = 0; v < static_cast<std::size_t>(num_views_); ++v)
      views_[v].prev_pose = pose[v];
    prev_interval_ = pair_interval;
    have_prev_pose_ = true;
    if (gap_ == 1) motion_ = T;  // the guess is a one-frame motion
    result.status = FrameStatus::kOk;
    result.T_prev_cur = T;
    T_world_ref_ = T_world_last_ = T_world_ref_ * T;
  }
  result.T_world_cur = T_world_last_;
  ref_timestamp_ = timestamp;
  gap_ = 1;
  rejections_ = 0;
  newest_ = 1 - newest_;
  ++frames_since_reset_;
  result.timings.total = ms_since(start);
  return result;
}

// --- public class: forwards to the implementation ---------------------------------------------

Odometry::Odometry(std::shared_ptr<const Model> model, const Isometry3& T_cam_lidar,
                   const OdometryOptions& options)
    : impl_(std::make_unique<OdometryImpl>(std::move(model), T_cam_lidar, options)) {}
Odometry::~Odometry() = default;
Odometry::Odometry(Odometry&&) noexcept = default;
Odometry& Odometry::operator=(Odometry&&) noexcept = default;

FrameResult Odometry::push(const float* points, std::size_t count, std::size_t stride,
                           double timestamp) {
  return impl_->push(points, count, stride, timestamp);
}
void Odometry::reset() { impl_->reset(); }
const OdometryOptions& Odometry::options() const noexcept { return impl_->options(); }
std::size_t Odometry::frames_since_reset() const noexcept { return impl_->frames_since_reset(); }

}  // namespace dslo
