#pragma once
// Exact k-nearest neighbours over a uniform 3-D voxel grid. LiDAR points lie on surfaces (ground,
// facades, cars), so the cell size is chosen from the *occupied* cells: a few passes shrink or grow
// it until an occupied cell holds about kPointsPerCell points. A query then visits a few shells of
// cells around its own instead of the whole set, and skips the rows of cells of a shell that lie
// wholly beyond its k-th best so far (a row of cells is one contiguous run of sorted points).
// Results are identical to knn_reference() (same d2 formula, compiled without FMA; ties by lower
// index), which tests/kernels/test_knn.cpp checks.
//
// Tie rule (docs/layer_graph.md decision 3): neighbours are ordered by the exact float32 squared
// distance d2 = (dx*dx + dy*dy) + dz*dz (kernels/distance.hpp), then by lower index. When k > n
// the n sorted neighbours are followed by copies of the first one.
//
// Why a grid and not a KD tree (an own one and FLANN's were measured and removed): the engine's
// sets are scans and their FPS samples, searched several times per frame with small k; the grid
// is built in O(n), searched without allocation, and was the fastest exact search measured here
// (bench/kernel_bench.cpp).
#include <cstdint>
#include <vector>

#include "kernels/types.hpp"

namespace dslo::kernels {

class GridKnn {
 public:
  /// Largest k search() accepts (its per-query buffer lives on the stack).
  static constexpr int kMaxK = 256;
  /// Most cells a grid may have (bounds the memory of cell_start_).
  static constexpr int kMaxCells = 1 << 16;

  /// Allocates for sets of up to max_n points; set_points() then allocates nothing for sets of up
  /// to max_n points (a larger set allocates once).
  void reserve(int max_n);

  /// Binds the grid to xyz (n, 3), n >= 1 (copied, sorted by cell). O(n) per sizing pass.
  void set_points(const float* xyz, int n);

  [[nodiscard]] int size() const { return n_; }
  [[nodiscard]] const float* xyz() const { return xyz_.data(); }

  /// k nearest points of each of m queries (m, 3): out_idx (m, k) int32, nearest first, ties by
  /// lower index; k > size() pads with the nearest. 1 <= k <= kMaxK and a bound set, else
  /// std::invalid_argument.
  /// Threads: OpenMP over queries (parallel_for), each query's result independent of the others,
  /// so identical for any num_threads. Searches smaller than 2048 pair rows stay on the calling
  /// thread. Allocates nothing. Thread-safe: search() is const; set_points() must not overlap it.
  void search(std::int32_t* out_idx, const float* queries, int m, int k, int num_threads) const;

 private:
  int n_ = 0;
  int g_[3] = {1, 1, 1};      // cells along x, y, z
  float min_[3] = {0, 0, 0};  // grid origin [m]
  float cell_ = 1;            // cell edge [m]
  std::vector<float> xyz_;    // (n, 3) the points as given
  // The points in cell order, by coordinate: x of every point, then y, then z, each run
  // followed by kScanPad floats, so that a scan reads whole 8-lane vectors (a structure of
  // arrays: a scan computes 8 distances at once).
  static constexpr int kScanPad = 8;
  std::vector<float> sorted_coords_;
  std::size_t coord_stride_ = 0;          // n + kScanPad
  std::vector<std::int32_t> sorted_idx_;  // (n) original index of each sorted point
  std::vector<std::int32_t> cell_start_;  // (cells + 1) first sorted point of each cell
  std::vector<std::int32_t> cell_of_;     // (n) cell of each point

  int bin(const float* p, int axis) const;
  void layout(float cell, const float* max);  // sets cell_ and g_ for this cell edge
  int occupied_cells(const float* xyz);       // bins every point, returns the occupied count
  void search_one(std::int32_t* out_idx, const float* q, int k) const;
};

/// Plain serial reference of GridKnn::search: full distance list, std::sort by (d2, index).
/// out_d2 (m, k) may be nullptr. Any k >= 1. Allocates.
void knn_reference(Index* out_idx, float* out_d2, const float* queries, int m, const float* xyz,
                   int n, int k);

}  // namespace dslo::kernels
