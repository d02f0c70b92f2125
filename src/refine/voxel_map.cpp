#include "refine/voxel_map.hpp"

#include <algorithm>
#include <stdexcept>

#include <Eigen/Eigenvalues>

#include "kernels/parallel.hpp"
#include "kernels/types.hpp"

namespace dslo::refine {

using kernels::sz;

namespace {
constexpr int kRefitBlock = 256;  // voxels a parallel block refits
}

void VoxelMap::allocate(const VoxelMapOptions& options) {
  if (!(options.voxel > 0) || options.capacity < 1)
    throw std::invalid_argument("VoxelMap: voxel and capacity must be positive");
  options_ = options;
  inv_voxel_ = 1.0 / options.voxel;
  const std::size_t n = sz(options.capacity);
  index_.reserve(options.capacity);
  // The pool's arrays are resident only as voxels are created (each is set when created).
  keys_ = PagedArray<std::uint64_t>(n);
  centre_.assign(n, Eigen::Vector3d::Zero());
  stats_ = PagedArray<Stats>(n);
  cells_ = PagedArray<Cell>(n);
  touched_ = PagedArray<std::int32_t>(n);
  size_ = 0;
  dropped_ = 0;
}

void VoxelMap::clear() {
  index_.clear();
  size_ = 0;
}

std::size_t VoxelMap::memory_bytes() const {
  const std::size_t n = keys_.size();
  return n * (sizeof(std::uint64_t) + sizeof(Eigen::Vector3d) + sizeof(Stats) + sizeof(Cell) +
              sizeof(std::int32_t)) +
         // the index: two slots of (key, value) and one remembered slot a voxel
         n * (2 * 16 + 4);
}

void VoxelMap::insert(const float* xyz, int n, const Eigen::Isometry3d& T, int num_threads) {
  const Eigen::Matrix3d R = T.linear();
  const Eigen::Vector3d t = T.translation();
  int touched = 0;
  // Chunks of kChunk points: the world points and their home slots (prefetched), the voxels
  // (found or created; their sums prefetched), then the sums.
  constexpr int kChunk = 128;
  Eigen::Vector3d q[kChunk];
  std::uint64_t keys[kChunk];
  std::size_t homes[kChunk];
  std::int32_t voxel[kChunk];
  for (int first = 0; first < n; first += kChunk) {
    const int count = std::min(kChunk, n - first);
    for (int j = 0; j < count; ++j) {
      const float* p = xyz + 3 * sz(first + j);
      q[j] = R * Eigen::Vector3d(p[0], p[1], p[2]) + t;
      keys[j] = key_of(q[j]);
      homes[j] = index_.home(keys[j]);
      index_.prefetch(homes[j]);
    }
    for (int j = 0; j < count; ++j) {
      std::int32_t v = index_.find_or_insert_at(homes[j], keys[j], size_);
      if (v == -1) {
        v = size_++;
        const std::size_t s = sz(v);
        keys_[s] = keys[j];
        centre_[s] = Eigen::Vector3d(voxel_coordinate(q[j].x() * inv_voxel_) + 0.5,
                                     voxel_coordinate(q[j].y() * inv_voxel_) + 0.5,
                                     voxel_coordinate(q[j].z() * inv_voxel_) + 0.5) *
                     options_.voxel;
        stats_[s] = Stats{};
        cells_[s] = Cell{};
      } else if (v >= 0) {
        __builtin_prefetch(&stats_[sz(v)]);
      } else {
        ++dropped_;  // the pool is full
      }
      voxel[j] = v;
    }
    for (int j = 0; j < count; ++j) {
      const std::int32_t v = voxel[j];
      if (v < 0) continue;
      Stats& st = stats_[sz(v)];
      if (st.count >= options_.max_points_per_voxel) continue;
      const Eigen::Vector3d d = q[j] - centre_[sz(v)];
      st.sum[0] += d.x();
      st.sum[1] += d.y();
      st.sum[2] += d.z();
      st.outer[0] += d.x() * d.x();
      st.outer[1] += d.x() * d.y();
      st.outer[2] += d.x() * d.z();
      st.outer[3] += d.y() * d.y();
      st.outer[4] += d.y() * d.z();
      st.outer[5] += d.z() * d.z();
      ++st.count;
      if (!st.dirty) {
        st.dirty = 1;
        touched_[sz(touched++)] = v;
      }
    }
  }
  const int blocks = (touched + kRefitBlock - 1) / kRefitBlock;
  kernels::parallel_for(blocks, num_threads, [&](int b, int) {
    const int end = std::min(touched, (b + 1) * kRefitBlock);
    for (int i = b * kRefitBlock; i < end; ++i) refit(sz(touched_[sz(i)]));
  });
}

void VoxelMap::refit(std::size_t v) {
  Stats& st = stats_[v];
  st.dirty = 0;
  Cell& cell = cells_[v];
  const double inv_n = 1.0 / st.count;
  const Eigen::Vector3d m(st.sum[0] * inv_n, st.sum[1] * inv_n, st.sum[2] * inv_n);
  const Eigen::Vector3d mean = centre_[v] + m;
  cell.mean[0] = mean.x();
  cell.mean[1] = mean.y();
  cell.mean[2] = mean.z();
  cell.valid = 0;
  if (st.count < std::max(options_.min_points_per_voxel, 3)) return;
  Eigen::Matrix3d C;
  C(0, 0) = st.outer[0] * inv_n - m.x() * m.x();
  C(0, 1) = C(1, 0) = st.outer[1] * inv_n - m.x() * m.y();
  C(0, 2) = C(2, 0) = st.outer[2] * inv_n - m.x() * m.z();
  C(1, 1) = st.outer[3] * inv_n - m.y() * m.y();
  C(1, 2) = C(2, 1) = st.outer[4] * inv_n - m.y() * m.z();
  C(2, 2) = st.outer[5] * inv_n - m.z() * m.z();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
  eig.computeDirect(C);
  const Eigen::Vector3d lambda = eig.eigenvalues();  // ascending
  const Eigen::Matrix3d U = eig.eigenvectors();
  if (!lambda.allFinite() || !U.allFinite()) return;
  // Not a plane: too narrow (a line), or too thick for its width (a corner, a bush).
  if (lambda(1) < options_.min_spread * options_.min_spread) return;
  if (lambda(0) > options_.max_thickness * lambda(1)) return;
  const Eigen::Vector3d normal = U.col(0);
  cell.normal[0] = static_cast<float>(normal.x());
  cell.normal[1] = static_cast<float>(normal.y());
  cell.normal[2] = static_cast<float>(normal.z());
  cell.weight =
      static_cast<float>(1.0 / std::max(lambda(0), options_.plane_noise * options_.plane_noise));
  cell.valid = 1;
}

void VoxelMap::prune(const Eigen::Vector3d& center, double radius) {
  const double r2 = radius * radius;
  int kept = 0;
  for (int v = 0; v < size_; ++v) {
    const std::size_t s = sz(v);
    if ((centre_[s] - center).squaredNorm() > r2) continue;
    if (kept != v) {
      const std::size_t k = sz(kept);
      keys_[k] = keys_[s];
      centre_[k] = centre_[s];
      stats_[k] = stats_[s];
      cells_[k] = cells_[s];
    }
    ++kept;
  }
  if (kept == size_) return;
  size_ = kept;
  rebuild_index();
}

void VoxelMap::rebuild_index() {
  index_.clear();
  for (int v = 0; v < size_; ++v) index_.find_or_insert(keys_[sz(v)], v);
}

}  // namespace dslo::refine
