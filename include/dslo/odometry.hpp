#pragma once
// dslo::Odometry: one stream of scans in, one pose per scan out. Holds the state DSLO carries
// across frames (cached pyramid, previous pose, LSTM state). Single-threaded from the caller's
// view (OpenMP inside); separate instances are independent and may run in separate threads.
#include <array>
#include <cstddef>
#include <memory>

#include <Eigen/Geometry>

#include "dslo/config.hpp"
#include "dslo/model.hpp"

namespace dslo {

/// A rigid transform [m] whose memory layout does not depend on SIMD flags: libdslo is usually
/// built with -march=native and its users may not be, and Eigen's aligned types would then differ
/// in layout across the library boundary. Converts implicitly to and from Eigen::Isometry3d.
using Isometry3 = Eigen::Transform<double, 3, Eigen::Isometry, Eigen::DontAlign>;

/// Why a frame produced (or did not produce) a pose. The per-frame path never throws for bad
/// input: it returns a status. Only kOk carries an estimate; kFirstFrame is the origin.
///
/// Frame health: every frame passes these checks, in this order, before its pose is returned and
/// before it can seed the next frame (OdometryOptions holds the limits):
///   kEmptyFrame / kTooFewPoints  how many points survived preprocessing;
///   kDegenerate                  the sampled points: enough distinct ones, a spread of at least
///                                min_extent, none beyond max_coordinate;
///   kNonFinite                   the frame's feature pyramid, then the pair's pose and LSTM state;
///   kImplausibleMotion           the pose against max_speed and max_turn_rate over the interval.
/// A frame that fails is dropped from the stream: it is not cached, so the next frame is matched
/// against the last accepted one (its reference), with that frame's pose as its sequential
/// initialisation (scaled to the longer interval: OdometryOptions::scale_init) and that pair's
/// LSTM state, exactly as if the failed frame had not been pushed (when the timestamps increase);
/// the frame index that seeds the sampling does not advance. Its result carries the
/// constant-velocity guess: T_prev_cur = the last accepted one-frame motion (identity before
/// there is one), T_world_cur = the previous frame's T_world_cur times that. After
/// `max_rejections` failed pairs in a row the last failed frame becomes the reference instead
/// (a restart: coarse estimate, zero state; the global pose continues from the guess).
enum class FrameStatus {
  kOk,            ///< relative and global pose estimated, and the frame passed every check
  kFirstFrame,    ///< first frame after construction/reset: cached, pose = identity
  kEmptyFrame,    ///< no point survived preprocessing (the guess is returned)
  kInvalidInput,  ///< null pointer with count > 0, stride < 3, or a non-finite timestamp
                  ///< (identity poses; the stream is untouched)
  kTooFewPoints,  ///< fewer than min_points survived preprocessing (the guess is returned)
  kDegenerate,    ///< the sampled points cannot be a scan: too few distinct, too small a spread
                  ///< or a coordinate beyond max_coordinate (the guess is returned)
  kNonFinite,     ///< the network produced a NaN or infinity: pyramid, pose or LSTM state (the
                  ///< guess is returned)
  kImplausibleMotion,  ///< the pose moves faster than max_speed or turns faster than
                       ///< max_turn_rate over the frame interval (the guess is returned)
  kRefineFallback,     ///< the network is off (RefinePrior::kConstantVelocity) and the
                       ///< refinement fell back: the constant-velocity guess (see `refine`)
};
const char* to_string(FrameStatus s) noexcept;

/// Where the initial pose (q0, t0) of level 3 came from (docs/network.md, "Level 3").
/// kSequentialScaled: the previous pair's pose scaled to this pair's interval
/// (OdometryOptions::scale_init).
enum class InitSource { kNone, kCoarse, kSequential, kSequentialScaled };

/// Wall-clock time of each stage of one push() [ms]. With sequential initialisation and pyramid
/// reuse (the defaults) level 3 runs inside the pyramid's parallel region, beside the frame's own
/// neighbour tables: `level3` is then its own time and is also part of `pyramid`.
struct StageTimings {
  double preprocess = 0, pyramid = 0, coarse = 0, level3 = 0, level2 = 0, level1 = 0, level0 = 0,
         refine = 0, total = 0;
};

struct FrameResult {
  FrameStatus status = FrameStatus::kInvalidInput;
  InitSource init = InitSource::kNone;
  /// kOk: frame t in the frame it was matched against, the last accepted one (frame t-1 unless
  /// frames in between failed the health check); otherwise the constant-velocity guess (camera-0)
  /// [m]. Always finite.
  Isometry3 T_prev_cur = Isometry3::Identity();
  /// Frame t in the first frame after reset (camera-0) [m]: the estimate for kOk, the
  /// extrapolated guess for a frame that failed a check. Always finite.
  Isometry3 T_world_cur = Isometry3::Identity();
  double timestamp = 0;         ///< as given to push() [s]
  std::size_t points_in = 0;    ///< points given
  std::size_t points_kept = 0;  ///< points surviving the filters (before sampling to N)
  StageTimings timings;
  /// The scan-to-map refinement (OdometryOptions::refine). When it is on, T_world_cur is the
  /// refined pose (refine.status == kApplied) or the refinement's fallback, the pose it started
  /// from (the network's, or constant velocity: see RefineReport), and T_prev_cur the motion
  /// since the previous frame's T_world_cur; `status` stays the network's health verdict.
  RefineReport refine;
  /// True only when the pose is an estimate that passed every check (never NaN).
  [[nodiscard]] bool ok() const noexcept { return status == FrameStatus::kOk; }
};

class OdometryImpl;

class Odometry {
 public:
  /// `T_cam_lidar` maps sensor points into the camera-0 frame (KITTI `Tr`).
  /// Throws dslo::Error for a null model, a T_cam_lidar that is not finite in float32 (the
  /// precision preprocessing uses), whose 3x3 part is not a rotation (to 1e-3), or whose
  /// translation is beyond 1000 m, and for options out of range.
  Odometry(std::shared_ptr<const Model> model, const Isometry3& T_cam_lidar,
           const OdometryOptions& options = {});
  ~Odometry();
  Odometry(Odometry&&) noexcept;
  Odometry& operator=(Odometry&&) noexcept;

  /// One scan: `count` points of `stride` floats each (x, y, z[, intensity, ...]) in the sensor
  /// frame [m], contiguous, taken at `timestamp` [s]. Non-finite points are dropped. The result
  /// passed the health check when ok() (see FrameStatus).
  FrameResult push(const float* points, std::size_t count, std::size_t stride, double timestamp);

  /// Forget the stream: the next push() is a first frame again.
  void reset();

  [[nodiscard]] const OdometryOptions& options() const noexcept;
  [[nodiscard]] std::size_t frames_since_reset() const noexcept;

 private:
  std::unique_ptr<OdometryImpl> impl_;
};

}  // namespace dslo
