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
/// input: it returns a status and leaves the stream's state as it was before the call.
enum class FrameStatus {
  kOk,            ///< relative and global pose estimated
  kFirstFrame,    ///< first frame after construction/reset: cached, pose = identity
  kEmptyFrame,    ///< no point survived preprocessing
  kInvalidInput,  ///< null pointer with count > 0, stride < 3, or a non-finite timestamp
};
const char* to_string(FrameStatus s) noexcept;

/// Where the initial pose (q0, t0) of level 3 came from (docs/network.md, "Level 3").
enum class InitSource { kNone, kCoarse, kSequential };

/// Wall-clock time of each stage of one push() [ms].
struct StageTimings {
  double preprocess = 0, pyramid = 0, coarse = 0, level3 = 0, level2 = 0, level1 = 0, level0 = 0,
         total = 0;
};

struct FrameResult {
  FrameStatus status = FrameStatus::kInvalidInput;
  InitSource init = InitSource::kNone;
  Isometry3 T_prev_cur = Isometry3::Identity();  ///< frame t in frame t-1 (camera-0) [m]
  Isometry3 T_world_cur =
      Isometry3::Identity();    ///< frame t in the first frame after reset (camera-0) [m]
  double timestamp = 0;         ///< as given to push() [s]
  std::size_t points_in = 0;    ///< points given
  std::size_t points_kept = 0;  ///< points surviving the filters (before sampling to N)
  StageTimings timings;
  [[nodiscard]] bool ok() const noexcept { return status == FrameStatus::kOk; }
};

class OdometryImpl;

class Odometry {
 public:
  /// `T_cam_lidar` maps sensor points into the camera-0 frame (KITTI `Tr`).
  /// Throws dslo::Error for a null model or a non-finite T_cam_lidar.
  Odometry(std::shared_ptr<const Model> model, const Isometry3& T_cam_lidar,
           const OdometryOptions& options = {});
  ~Odometry();
  Odometry(Odometry&&) noexcept;
  Odometry& operator=(Odometry&&) noexcept;

  /// One scan: `count` points of `stride` floats each (x, y, z[, intensity, ...]) in the sensor
  /// frame [m], contiguous. Non-finite points are dropped.
  FrameResult push(const float* points, std::size_t count, std::size_t stride, double timestamp);

  /// Forget the stream: the next push() is a first frame again.
  void reset();

  [[nodiscard]] const OdometryOptions& options() const noexcept;
  [[nodiscard]] std::size_t frames_since_reset() const noexcept;

 private:
  std::unique_ptr<OdometryImpl> impl_;
};

}  // namespace dslo
