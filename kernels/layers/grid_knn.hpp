#pragma once
// Exact k-nearest neighbours over a uniform 3-D voxel grid. LiDAR points lie on surfaces (ground,
// facades, cars), so the cell size is chosen from the *occupied* cells: a few passes shrink or grow
// it until an occupied cell holds about kPointsPerCell points. A query then visits a few shells of
// cells around its own instead of the whole set. Results are identical to
// kernels::knn_reference (same d2 formula, compiled without FMA; ties by lower index), which
// tests/layers checks.
//
// Why here and not kernels::KnnIndex: the engine needs an exact search that allocates nothing
// per frame (KnnIndex's brute force is exact but O(m n); its KD tree allocates inside FLANN).
#include <cstdint>
#include <vector>

namespace dslo::layers {

class GridKnn {
 public:
  /// Largest k search() accepts (its per-query buffer lives on the stack).
  static constexpr int kMaxK = 256;
  /// Most cells a grid may have (bounds the memory of cell_start_).
  static constexpr int kMaxCells = 1 << 16;

  /// Allocates for sets of up to max_n points; set_points() then allocates nothing.
  void reserve(int max_n);

  /// Binds the grid to xyz (n, 3), n >= 1 (copied, sorted by cell). O(n) per sizing pass.
  void set_points(const float* xyz, int n);

  [[nodiscard]] int size() const { return n_; }
  [[nodiscard]] const float* xyz() const { return xyz_.data(); }

  /// k nearest points of each of m queries (m, 3): out_idx (m, k) int32, nearest first, ties by
  /// lower index; k > size() pads with the nearest. 1 <= k <= kMaxK.
  /// Threads: OpenMP over queries, each query's result independent of the others. Allocates nothing.
  void search(std::int32_t* out_idx, const float* queries, int m, int k, int num_threads) const;

 private:
  int n_ = 0;
  int g_[3] = {1, 1, 1};          // cells along x, y, z
  float min_[3] = {0, 0, 0};      // grid origin [m]
  float cell_ = 1;                // cell edge [m]
  std::vector<float> xyz_;                // (n, 3) the points as given
  std::vector<float> sorted_xyz_;         // (n, 3) points in cell order
  std::vector<std::int32_t> sorted_idx_;  // (n) original index of each sorted point
  std::vector<std::int32_t> cell_start_;  // (cells + 1) first sorted point of each cell
  std::vector<std::int32_t> cell_of_;     // (n) cell of each point

  int bin(const float* p, int axis) const;
  void layout(float cell, const float* max);  // sets cell_ and g_ for this cell edge
  int occupied_cells(const float* xyz);       // bins every point, returns the occupied count
  void search_one(std::int32_t* out_idx, const float* q, int k, float* d2_buf) const;
};

}  // namespace dslo::layers
