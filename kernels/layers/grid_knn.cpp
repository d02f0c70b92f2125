// Compiled with -ffp-contract=off (kernels/layers/CMakeLists.txt): the distances select neighbours.
#include "kernels/layers/grid_knn.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "kernels/distance.hpp"

namespace dslo::layers {
namespace {

constexpr int kPointsPerCell = 8;  // target occupancy: a few rings hold k = 32 neighbours
constexpr int kMaxCellsPerAxis = 256;

}  // namespace

void GridKnn::reserve(int max_n) {
  const auto n = static_cast<std::size_t>(std::max(1, max_n));
  xyz_.reserve(3 * n);
  sorted_xyz_.reserve(3 * n);
  sorted_idx_.reserve(n);
  cell_of_.reserve(n);
  cell_start_.reserve(static_cast<std::size_t>(kMaxCellsPerAxis) * kMaxCellsPerAxis + 1);
}

void GridKnn::set_points(const float* xyz, int n) {
  n_ = n;
  const auto un = static_cast<std::size_t>(n);
  xyz_.assign(xyz, xyz + 3 * un);  // within the reserved capacity: no allocation
  float max_x = -std::numeric_limits<float>::infinity(), max_z = max_x;
  min_x_ = std::numeric_limits<float>::infinity();
  min_z_ = min_x_;
  for (std::size_t i = 0; i < un; ++i) {
    min_x_ = std::min(min_x_, xyz[3 * i]);
    max_x = std::max(max_x, xyz[3 * i]);
    min_z_ = std::min(min_z_, xyz[3 * i + 2]);
    max_z = std::max(max_z, xyz[3 * i + 2]);
  }
  // Square-ish cells holding kPointsPerCell points on average (extents floored at 1 mm).
  const double ext_x = std::max(1e-3, static_cast<double>(max_x) - static_cast<double>(min_x_));
  const double ext_z = std::max(1e-3, static_cast<double>(max_z) - static_cast<double>(min_z_));
  const double cell = std::sqrt(ext_x * ext_z * kPointsPerCell / std::max(1, n));
  gx_ = std::clamp(static_cast<int>(std::ceil(ext_x / cell)), 1, kMaxCellsPerAxis);
  gz_ = std::clamp(static_cast<int>(std::ceil(ext_z / cell)), 1, kMaxCellsPerAxis);
  // Slightly larger cells so max_x and max_z fall inside the last cell.
  cell_x_ = static_cast<float>(ext_x / gx_ * (1.0 + 1e-6));
  cell_z_ = static_cast<float>(ext_z / gz_ * (1.0 + 1e-6));

  // Counting sort by cell (stable: index order inside a cell).
  const auto cells = static_cast<std::size_t>(gx_) * static_cast<std::size_t>(gz_);
  cell_start_.assign(cells + 1, 0);
  cell_of_.resize(un);
  for (std::size_t i = 0; i < un; ++i) {
    const int cx = std::clamp(static_cast<int>((xyz[3 * i] - min_x_) / cell_x_), 0, gx_ - 1);
    const int cz = std::clamp(static_cast<int>((xyz[3 * i + 2] - min_z_) / cell_z_), 0, gz_ - 1);
    cell_of_[i] = cz * gx_ + cx;
    ++cell_start_[static_cast<std::size_t>(cell_of_[i]) + 1];
  }
  for (std::size_t c = 0; c < cells; ++c) cell_start_[c + 1] += cell_start_[c];
  sorted_xyz_.resize(3 * un);
  sorted_idx_.resize(un);
  // cell_of_ becomes the write cursor of each point's cell, walked in index order.
  for (std::size_t i = 0; i < un; ++i) {
    const auto slot = static_cast<std::size_t>(cell_start_[static_cast<std::size_t>(cell_of_[i])]++);
    sorted_idx_[slot] = static_cast<std::int32_t>(i);
    std::copy(xyz + 3 * i, xyz + 3 * i + 3, sorted_xyz_.data() + 3 * slot);
  }
  // Undo the cursor advance: start of cell c is now the end of cell c - 1.
  for (std::size_t c = cells; c > 0; --c) cell_start_[c] = cell_start_[c - 1];
  cell_start_[0] = 0;
}

void GridKnn::search_one(std::int32_t* out_idx, const float* q, int k, float* d2) const {
  const int kk = std::min(k, n_);
  int count = 0;
  // Insert (d, i) into the sorted buffer of the kk best by (d2, index).
  auto insert = [&](float d, std::int32_t i) {
    if (count == kk && !(d < d2[kk - 1] || (d == d2[kk - 1] && i < out_idx[kk - 1]))) return;
    int p = count < kk ? count++ : kk - 1;
    while (p > 0 && (d < d2[p - 1] || (d == d2[p - 1] && i < out_idx[p - 1]))) {
      d2[p] = d2[p - 1];
      out_idx[p] = out_idx[p - 1];
      --p;
    }
    d2[p] = d;
    out_idx[p] = i;
  };
  const int cx = std::clamp(static_cast<int>(std::floor((q[0] - min_x_) / cell_x_)), 0, gx_ - 1);
  const int cz = std::clamp(static_cast<int>(std::floor((q[2] - min_z_) / cell_z_)), 0, gz_ - 1);
  auto scan_cell = [&](int x, int z) {
    const auto c = static_cast<std::size_t>(z) * static_cast<std::size_t>(gx_) + static_cast<std::size_t>(x);
    for (std::int32_t s = cell_start_[c]; s < cell_start_[c + 1]; ++s)
      insert(kernels::squared_distance(q, sorted_xyz_.data() + 3 * static_cast<std::size_t>(s)),
             sorted_idx_[static_cast<std::size_t>(s)]);
  };
  const double inf = std::numeric_limits<double>::infinity();
  for (int r = 0;; ++r) {
    // Ring r: the cells at Chebyshev distance r from (cx, cz), clipped to the grid.
    const int x0 = cx - r, x1 = cx + r, z0 = cz - r, z1 = cz + r;
    for (int x = std::max(x0, 0); x <= std::min(x1, gx_ - 1); ++x) {
      if (z0 >= 0) scan_cell(x, z0);
      if (z1 < gz_ && r > 0) scan_cell(x, z1);
    }
    for (int z = std::max(z0 + 1, 0); z <= std::min(z1 - 1, gz_ - 1); ++z) {
      if (x0 >= 0) scan_cell(x0, z);
      if (x1 < gx_ && r > 0) scan_cell(x1, z);
    }
    // Lower bound on the distance of every point outside the visited box (in x-z only).
    const double qx = q[0], qz = q[2], mx = min_x_, mz = min_z_, sx = cell_x_, sz = cell_z_;
    const double left = x0 <= 0 ? inf : qx - (mx + x0 * sx);
    const double right = x1 >= gx_ - 1 ? inf : (mx + (x1 + 1) * sx) - qx;
    const double near = z0 <= 0 ? inf : qz - (mz + z0 * sz);
    const double far = z1 >= gz_ - 1 ? inf : (mz + (z1 + 1) * sz) - qz;
    const double bound = std::min(std::min(left, right), std::min(near, far));
    if (bound == inf) break;  // every cell visited
    // Done when the k-th best is strictly closer than anything outside, with a margin for the
    // float rounding of d2 (relative 1e-5 >> a few ulp) so equal-distance ties cannot hide outside.
    // Points are binned in float arithmetic, so a cell boundary is only known to ~1e-5 m: shrink
    // the bound by 1e-4 m first.
    const double safe = bound - 1e-4;
    if (count == kk && safe > 0 && static_cast<double>(d2[kk - 1]) < safe * safe * (1.0 - 1e-5)) break;
  }
  for (int j = kk; j < k; ++j) out_idx[j] = out_idx[0];  // k > n: pad with the nearest
}

void GridKnn::search(std::int32_t* out_idx, const float* queries, int m, int k, int num_threads) const {
#pragma omp parallel for num_threads(num_threads) schedule(static)
  for (int i = 0; i < m; ++i) {
    float d2[kMaxK];
    search_one(out_idx + static_cast<std::size_t>(i) * static_cast<std::size_t>(k), queries + 3 * static_cast<std::size_t>(i), k, d2);
  }
}

}  // namespace dslo::layers
