#include "refine/downsample.hpp"

#include <algorithm>
#include <cmath>

#include "kernels/types.hpp"

namespace dslo::refine {

using kernels::sz;

void VoxelDownsampler::reserve(int max_points) {
  max_points_ = std::max(max_points, 1);
  hash_.reserve(max_points_);
  sum_ = PagedArray<double>(3 * sz(max_points_));
  count_ = PagedArray<int>(sz(max_points_));
}

int VoxelDownsampler::downsample(float* out, const float* points, std::size_t count,
                                 std::size_t stride, double voxel, double min_range,
                                 double max_range) {
  hash_.clear();
  const double inv = 1.0 / voxel;
  const double lo2 = min_range * min_range, hi2 = max_range * max_range;
  int m = 0;
  std::size_t in_range = 0;
  // Chunks of kChunk points: the keys and home slots first (prefetching the slots), then the
  // lookups. Consecutive points of a scan often share a voxel: the last one is remembered.
  constexpr std::size_t kChunk = 128;
  std::uint64_t keys[kChunk];
  std::size_t homes[kChunk];
  std::uint64_t last_key = VoxelHash::kEmpty;
  std::size_t last_v = 0;
  for (std::size_t first = 0; first < count; first += kChunk) {
    const std::size_t n = std::min(kChunk, count - first);
    for (std::size_t j = 0; j < n; ++j) {
      const float* p = points + (first + j) * stride;
      const double x = p[0], y = p[1], z = p[2];
      const double r2 = x * x + y * y + z * z;
      if (!(r2 >= lo2 && r2 <= hi2)) {  // also drops NaN and inf
        keys[j] = VoxelHash::kEmpty;
        continue;
      }
      keys[j] = pack_voxel(voxel_coordinate(x * inv), voxel_coordinate(y * inv),
                           voxel_coordinate(z * inv));
      homes[j] = hash_.home(keys[j]);
      if (keys[j] != last_key) hash_.prefetch(homes[j]);
    }
    for (std::size_t j = 0; j < n; ++j) {
      const std::uint64_t key = keys[j];
      if (key == VoxelHash::kEmpty) continue;
      ++in_range;
      std::size_t v;
      if (key == last_key) {
        v = last_v;
      } else {
        const std::int32_t found = hash_.find_or_insert_at(homes[j], key, m);
        if (found >= 0) {
          v = sz(found);
        } else if (found == -1) {
          v = sz(m++);
          sum_[3 * v] = sum_[3 * v + 1] = sum_[3 * v + 2] = 0.0;
          count_[v] = 0;
        } else {
          continue;  // every voxel taken
        }
        last_key = key;
        last_v = v;
      }
      const float* p = points + (first + j) * stride;
      sum_[3 * v] += double{p[0]};
      sum_[3 * v + 1] += double{p[1]};
      sum_[3 * v + 2] += double{p[2]};
      ++count_[v];
    }
  }
  in_range_ = in_range;
  for (std::size_t v = 0; v < sz(m); ++v) {
    const double inv_n = 1.0 / count_[v];
    for (std::size_t c = 0; c < 3; ++c)
      out[3 * v + c] = static_cast<float>(sum_[3 * v + c] * inv_n);
  }
  return m;
}

}  // namespace dslo::refine
