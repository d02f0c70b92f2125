#pragma once
// Voxel-grid downsampling: the centroid of the points in each voxel of a grid of edge `voxel`
// (aligned to the frame's origin), one output point a voxel, in the order of each voxel's first
// point. Serial and deterministic. Allocates in reserve() only.
#include <cstddef>
#include <vector>

#include "refine/paged_array.hpp"
#include "refine/voxel_hash.hpp"

namespace dslo::refine {

class VoxelDownsampler {
 public:
  /// Room for inputs of up to max_points points (more are ignored: see downsample()). Allocates.
  void reserve(int max_points);
  [[nodiscard]] int max_points() const { return max_points_; }

  /// Points (count, stride floats; x, y, z first) whose range |p| lies in [min_range, max_range]
  /// (non-finite ones never do) -> the voxel centroids, out (m, 3), m returned. At most
  /// max_points() voxels are formed; points of further voxels are dropped.
  int downsample(float* out, const float* points, std::size_t count, std::size_t stride,
                 double voxel, double min_range, double max_range);

  /// Points accepted by the range filter in the last call.
  [[nodiscard]] std::size_t points_in_range() const { return in_range_; }

 private:
  VoxelHash hash_;
  PagedArray<double> sum_;  ///< (max_points, 3)
  PagedArray<int> count_;   ///< (max_points)
  int max_points_ = 0;
  std::size_t in_range_ = 0;
};

}  // namespace dslo::refine
