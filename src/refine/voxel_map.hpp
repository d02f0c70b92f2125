#pragma once
// The local map: Gaussian voxels (mean and covariance of the registered scans' points in each
// voxel of edge `voxel`, world frame), bounded in extent (prune() drops voxels far from the
// sensor) and in voxels (a fixed pool: a full map takes no new voxels). All memory is allocated
// in allocate(); inserting, pruning and clearing allocate nothing.
//
// Each voxel keeps its points' sums (relative to its centre, in double) up to
// max_points_per_voxel points; after an insert, the voxels that changed are refitted to a plane:
// the mean, the normal u_0 (the covariance's eigenvector of the smallest eigenvalue lambda_0) and
// the weight 1 / max(lambda_0, plane_noise^2). A voxel is matched only when it is a plane: at
// least min_points_per_voxel points spread at least min_spread along a second direction
// (lambda_1 >= min_spread^2), so that a single scan line (a ring on the ground, which moves with
// the sensor) never defines a normal, and thin for their width (lambda_0 <= max_thickness
// lambda_1), so that a corner (a wall meeting the ground) or a bush is no plane either. Only the
// distance to the plane counts: a voxel does not pull a point along its surface, so a featureless
// scene stays unconstrained (and is detected).
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "refine/paged_array.hpp"
#include "refine/voxel_hash.hpp"

namespace dslo::refine {

struct VoxelMapOptions {
  double voxel = 1.0;      ///< voxel edge [m]
  int capacity = 1 << 17;  ///< most voxels
  int max_points_per_voxel = 20;
  int min_points_per_voxel = 4;  ///< fewer: not matched
  double plane_noise = 0.03;     ///< [m]
  double min_spread = 0.1;       ///< [m]
  double max_thickness = 0.1;    ///< largest lambda_0 / lambda_1 of a plane
};

class VoxelMap {
 public:
  /// What registration reads of a voxel.
  struct Cell {
    double mean[3];   ///< world frame [m]
    float normal[3];  ///< unit
    float weight;     ///< 1 / max(lambda_0, plane_noise^2) [1/m^2]
    std::int32_t valid;
  };

  /// Sizes the pool and the index. Throws std::invalid_argument for a non-positive voxel or
  /// capacity. Allocates.
  void allocate(const VoxelMapOptions& options);
  void clear();

  /// Points xyz (n, 3) of a scan posed at T (sensor -> world). Points beyond the pool's room are
  /// dropped (dropped_points()). Refits the voxels that changed, over `num_threads` threads in
  /// fixed blocks (the result does not depend on the thread count).
  void insert(const float* xyz, int n, const Eigen::Isometry3d& T, int num_threads);

  /// Drops every voxel whose centre is farther than `radius` from `center`; keeps the others in
  /// their order. O(size).
  void prune(const Eigen::Vector3d& center, double radius);

  /// The voxel holding world point q, or nullptr.
  [[nodiscard]] const Cell* find(const Eigen::Vector3d& q) const {
    const std::int32_t i = index_.find(key_of(q));
    return i >= 0 ? &cells_[static_cast<std::size_t>(i)] : nullptr;
  }

  // find() in steps, so that a caller can prefetch a block of lookups (registration.cpp):
  // key_of, home, prefetch_slot; find_at; prefetch_cell, cell.
  [[nodiscard]] std::uint64_t key_of(const Eigen::Vector3d& q) const {
    return pack_voxel(voxel_coordinate(q.x() * inv_voxel_), voxel_coordinate(q.y() * inv_voxel_),
                      voxel_coordinate(q.z() * inv_voxel_));
  }
  [[nodiscard]] std::size_t home(std::uint64_t key) const { return index_.home(key); }
  void prefetch_slot(std::size_t slot) const { index_.prefetch(slot); }
  /// The voxel index of `key` (home slot `slot`), or -1.
  [[nodiscard]] std::int32_t find_at(std::size_t slot, std::uint64_t key) const {
    return index_.find_at(slot, key);
  }
  void prefetch_cell(std::int32_t v) const {
    __builtin_prefetch(&cells_[static_cast<std::size_t>(v)]);
  }
  [[nodiscard]] const Cell& cell(std::int32_t v) const {
    return cells_[static_cast<std::size_t>(v)];
  }

  [[nodiscard]] int size() const { return size_; }
  [[nodiscard]] int capacity() const { return options_.capacity; }
  [[nodiscard]] const VoxelMapOptions& options() const { return options_; }
  [[nodiscard]] long dropped_points() const { return dropped_; }
  /// Bytes held (constant after allocate()).
  [[nodiscard]] std::size_t memory_bytes() const;

 private:
  struct Stats {
    double sum[3];    ///< of p - centre
    double outer[6];  ///< of (p - centre)(p - centre)^T: xx, xy, xz, yy, yz, zz
    std::int32_t count;
    std::int32_t dirty;
  };
  void refit(std::size_t v);
  void rebuild_index();

  VoxelMapOptions options_;
  double inv_voxel_ = 1.0;
  VoxelHash index_;
  PagedArray<std::uint64_t> keys_;       ///< (capacity)
  std::vector<Eigen::Vector3d> centre_;  ///< (capacity) [m]
  PagedArray<Stats> stats_;              ///< (capacity)
  PagedArray<Cell> cells_;               ///< (capacity)
  PagedArray<std::int32_t> touched_;     ///< (capacity) voxels changed by the current insert
  int size_ = 0;
  long dropped_ = 0;
};

}  // namespace dslo::refine
