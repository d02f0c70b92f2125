#include "dslo/odometry.hpp"

#include <chrono>
#include <cmath>

#include <omp.h>

#include "dslo/error.hpp"
#include "model/model_impl.hpp"
#include "odometry/odometry_impl.hpp"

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
  }
  return "unknown";
}

OdometryImpl::OdometryImpl(std::shared_ptr<const Model> model, const Isometry3& T_cam_lidar,
                           const OdometryOptions& options)
    : model_(std::move(model)), options_(options) {
  if (!model_) throw Error("Odometry: null model");
  if (!T_cam_lidar.matrix().allFinite()) throw Error("Odometry: T_cam_lidar is not finite");
  // omp_get_max_threads() is read, never set: the thread count travels as an explicit argument.
  threads_ = options_.num_threads > 0 ? options_.num_threads : omp_get_max_threads();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      T_cam_lidar_[4 * r + c] = static_cast<float>(T_cam_lidar.matrix()(r, c));
  const ModelConfig& config = model_->config();
  for (auto& f : frames_) f.allocate(config);
  for (auto& s : states_) s.allocate(config);
  ws_.allocate(config, model_->impl().weights(), threads_);
  reset();
}

void OdometryImpl::reset() {
  frames_since_reset_ = 0;
  have_prev_pose_ = false;
  prev_pose_ = kernels::Pose{};
  T_world_prev_ = Isometry3::Identity();
  for (auto& f : frames_) f.valid = false;
  for (auto& s : states_) s.valid = false;
}

FrameResult OdometryImpl::push(const float* points, std::size_t count, std::size_t stride,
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
  network::FramePyramid& cur = frames_[static_cast<std::size_t>(1 - newest_)];
  network::FramePyramid& prev = frames_[static_cast<std::size_t>(newest_)];
  auto clock = std::chrono::steady_clock::now();
  const std::size_t kept =
      count == 0 ? 0
                 : network::preprocess(cur.points.data(), points, count, stride, T_cam_lidar_,
                                       config, frames_since_reset_, preprocess_);
  result.points_kept = kept;
  result.timings.preprocess = ms_since(clock);
  if (kept == 0) {
    result.status = FrameStatus::kEmptyFrame;
    result.timings.total = ms_since(start);
    return result;
  }
  if (hook != nullptr) (*hook)("preprocessed", cur.points.data(), nullptr, config.num_points, 3);

  // Point feature pyramid of frame t (spatial reuse: it serves as the reference of the next pair).
  const bool first = !prev.valid;
  clock = std::chrono::steady_clock::now();
  network::build_pyramid(cur, weights, config, /*source_neighbourhoods=*/!first, ws_, hook);
  if (!first && !options_.reuse_pyramid)
    network::build_pyramid(prev, weights, config, /*source_neighbourhoods=*/false, ws_, nullptr);
  result.timings.pyramid = ms_since(clock);

  if (first) {
    // First frame after a reset: it only fills the cache; P_0 = I.
    result.status = FrameStatus::kFirstFrame;
  } else {
    const bool sequential = options_.sequential_init && have_prev_pose_;
    const network::PairState* state_in =
        options_.temporal ? &states_[static_cast<std::size_t>(state_)] : nullptr;
    network::PairState& state_out = states_[static_cast<std::size_t>(1 - state_)];
    network::PairTimings pair_timings;
    const kernels::Pose pose =
        network::run_pair(cur, prev, sequential ? &prev_pose_ : nullptr, state_in, options_.relay,
                          weights, config, state_out, ws_, pair_timings, hook);
    state_ = 1 - state_;
    prev_pose_ = pose;
    have_prev_pose_ = true;
    result.status = FrameStatus::kOk;
    result.init = sequential ? InitSource::kSequential : InitSource::kCoarse;
    result.T_prev_cur = to_isometry(pose);
    T_world_prev_ = T_world_prev_ * result.T_prev_cur;
    result.timings.coarse = pair_timings.coarse;
    result.timings.level3 = pair_timings.level3;
    result.timings.level2 = pair_timings.level2;
    result.timings.level1 = pair_timings.level1;
    result.timings.level0 = pair_timings.level0;
  }
  result.T_world_cur = T_world_prev_;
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
