#pragma once
// Preprocessing of one scan (docs/network.md "Preprocessing"; docs/layer_graph.md decision 1):
// drop non-finite points, Tr into the camera-0 frame (float32, fixed element order), drop ground
// (y <= ground_y_max kept), crop (|x| < crop_abs_x, |z| < crop_abs_z), then exactly N points by
// a SplitMix64-driven Fisher-Yates shuffle of the survivors. Compiled with -ffp-contract=off:
// the transformed points feed FPS and kNN, which must see the reference's bits.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "dslo/config.hpp"

namespace dslo::network {

/// The standard SplitMix64 (decision 1).
class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t state) : state_(state) {}
  std::uint64_t next() {
    state_ += 0x9E3779B97F4A7C15ull;
    std::uint64_t z = state_;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }

 private:
  std::uint64_t state_;
};

/// Buffers that grow to 1.25 x the largest scan seen (so a stream whose scans vary by less than
/// that allocates only on its first frame). Owned by one stream.
struct PreprocessScratch {
  std::vector<float> cam;  ///< (kept, 3) the surviving points in the camera frame, in input order
  std::vector<std::int32_t> survivors;  ///< (kept) slots into `cam`, shuffled to draw the N samples
  void reserve(std::size_t count);
};

/// T_cam_lidar (3x4 row-major, float32: rotation | translation [m]).
///   points_cam (N, 3) out: the sampled camera-frame points, N = config.num_points
///   points     (count, stride) sensor-frame x, y, z[, ...] [m]
/// Returns the number of survivors before sampling; 0 means an empty frame (points_cam untouched).
std::size_t preprocess(float* points_cam, const float* points, std::size_t count,
                       std::size_t stride, const float* T_cam_lidar, const ModelConfig& config,
                       std::uint64_t frame_index, PreprocessScratch& scratch);

}  // namespace dslo::network
