// Compiled with -ffp-contract=off (kernels/CMakeLists.txt): the distances select neighbours.
#include "kernels/knn.hpp"

#if defined(__AVX2__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "kernels/distance.hpp"
#include "kernels/parallel.hpp"

namespace dslo::kernels {
namespace {

constexpr double kPointsPerCell = 6;  // target occupancy of an occupied cell
constexpr int kSizingPasses = 3;

// Lower bound on the distance from coordinate qa to cell `index` of an axis (origin, cell edge),
// less the binning margin of search_one's stopping rule (1e-4 m): 0 inside or near the cell.
inline double cell_gap(double qa, double origin, double cell, int index) {
  const double below = origin + index * cell - qa;
  const double above = qa - (origin + (index + 1) * cell);
  return std::max(0.0, std::max(below, above) - 1e-4);
}

}  // namespace

void GridKnn::reserve(int max_n) {
  const auto n = static_cast<std::size_t>(std::max(1, max_n));
  xyz_.reserve(3 * n);
  sorted_coords_.reserve(3 * (n + kScanPad));
  sorted_idx_.reserve(n);
  cell_of_.reserve(n);
  cell_start_.reserve(static_cast<std::size_t>(kMaxCells) + 1);
}

int GridKnn::bin(const float* p, int axis) const {
  // Clamped before the conversion: a coordinate far outside the grid (a warp by an absurd pose)
  // would overflow the int, and NaN has no cell (both undefined behaviour); NaN goes to cell 0.
  const float f = std::floor((p[axis] - min_[axis]) / cell_);
  const int last = g_[axis] - 1;
  if (!(f > 0.f)) return 0;
  return f < static_cast<float>(last) ? static_cast<int>(f) : last;
}

void GridKnn::layout(float cell, const float* max) {
  // Grow the cell until the grid fits kMaxCells.
  for (;;) {
    cell_ = cell;
    long long total = 1;
    for (int a = 0; a < 3; ++a) {
      const double extent = static_cast<double>(max[a]) - static_cast<double>(min_[a]);
      // Capped before the conversion (a huge extent would overflow the int); an infinite one
      // gets one cell, which every search then scans whole (still exact).
      const double cells = std::floor(extent / static_cast<double>(cell)) + 1;
      g_[a] = !std::isfinite(extent) ? 1
              : cells > kMaxCells    ? kMaxCells + 1
                                     : std::max(1, static_cast<int>(cells));
      total *= g_[a];
    }
    if (total <= kMaxCells) return;
    cell *= 1.25f;
  }
}

int GridKnn::occupied_cells(const float* xyz) {
  const auto cells = static_cast<std::size_t>(g_[0]) * static_cast<std::size_t>(g_[1]) *
                     static_cast<std::size_t>(g_[2]);
  cell_start_.assign(cells + 1, 0);  // within the reserved capacity
  int occupied = 0;
  for (std::size_t i = 0; i < static_cast<std::size_t>(n_); ++i) {
    const float* p = xyz + 3 * i;
    const int c = (bin(p, 2) * g_[1] + bin(p, 1)) * g_[0] + bin(p, 0);
    cell_of_[i] = c;
    occupied += cell_start_[static_cast<std::size_t>(c) + 1]++ == 0;
  }
  return occupied;
}

void GridKnn::set_points(const float* xyz, int n) {
  n_ = n;
  const auto un = static_cast<std::size_t>(n);
  xyz_.assign(xyz, xyz + 3 * un);  // within the reserved capacity: no allocation
  cell_of_.resize(un);
  float max[3];
  for (int a = 0; a < 3; ++a) {
    min_[a] = std::numeric_limits<float>::infinity();
    max[a] = -min_[a];
  }
  for (std::size_t i = 0; i < un; ++i)
    for (int a = 0; a < 3; ++a) {
      min_[a] = std::min(min_[a], xyz[3 * i + static_cast<std::size_t>(a)]);
      max[a] = std::max(max[a], xyz[3 * i + static_cast<std::size_t>(a)]);
    }
  // First guess: points spread over the bounding box's largest face; then rescale from the
  // measured occupancy (points on surfaces: occupancy scales with the cell's area).
  double ext[3];
  for (int a = 0; a < 3; ++a)
    ext[a] = std::max(1e-3, static_cast<double>(max[a]) - static_cast<double>(min_[a]));
  std::sort(ext, ext + 3);
  float cell = static_cast<float>(std::sqrt(ext[1] * ext[2] * kPointsPerCell / std::max(1, n)));
  for (int pass = 0;; ++pass) {
    layout(std::max(cell, 1e-4f), max);
    const int occupied = occupied_cells(xyz);
    const double mean = static_cast<double>(n) / occupied;
    if (pass + 1 == kSizingPasses || std::fabs(mean / kPointsPerCell - 1.0) < 0.3) break;
    cell = static_cast<float>(static_cast<double>(cell_) * std::sqrt(kPointsPerCell / mean));
  }

  // Counting sort by cell (stable: index order inside a cell). cell_start_ holds the counts.
  const auto cells = static_cast<std::size_t>(g_[0]) * static_cast<std::size_t>(g_[1]) *
                     static_cast<std::size_t>(g_[2]);
  for (std::size_t c = 0; c < cells; ++c) cell_start_[c + 1] += cell_start_[c];
  coord_stride_ = un + kScanPad;
  sorted_coords_.assign(3 * coord_stride_, 0.f);  // within the reserved capacity
  float* sorted_x = sorted_coords_.data();
  float* sorted_y = sorted_x + coord_stride_;
  float* sorted_z = sorted_y + coord_stride_;
  sorted_idx_.resize(un);
  // cell_start_[c] is advanced as the write cursor of cell c, then shifted back.
  for (std::size_t i = 0; i < un; ++i) {
    const auto slot =
        static_cast<std::size_t>(cell_start_[static_cast<std::size_t>(cell_of_[i])]++);
    sorted_idx_[slot] = static_cast<std::int32_t>(i);
    sorted_x[slot] = xyz[3 * i];
    sorted_y[slot] = xyz[3 * i + 1];
    sorted_z[slot] = xyz[3 * i + 2];
  }
  for (std::size_t c = cells; c > 0; --c) cell_start_[c] = cell_start_[c - 1];
  cell_start_[0] = 0;
}

void GridKnn::search_one(std::int32_t* out_idx, const float* q, int k) const {
  if (!std::isfinite(q[0]) || !std::isfinite(q[1]) || !std::isfinite(q[2])) {
    // A non-finite query (warped by a non-finite pose) has no nearest points, and the shell
    // search below would stop early with part of the row unwritten: the first points in index
    // order instead, so every index stays in range (the stream reports such a frame non-finite).
    for (int j = 0; j < k; ++j) out_idx[j] = j < n_ ? j : 0;
    return;
  }
  const int kk = std::min(k, n_);
  // The kk best so far, sorted, as 64-bit keys: the bits of d2 above the index. A squared
  // distance is >= 0 (or +inf), and the bits of such floats order as the values do, so the keys
  // order as (d2, index) with one integer comparison (a NaN distance, from a NaN point, which the
  // engine's sets never hold, counts as +inf).
  alignas(32) std::uint64_t best[kMaxK];
  int count = 0;
  auto key_of = [](float d, std::int32_t i) {
    if (std::isnan(d)) d = std::numeric_limits<float>::infinity();
    std::uint32_t bits;
    std::memcpy(&bits, &d, sizeof bits);
    return (static_cast<std::uint64_t>(bits) << 32) | static_cast<std::uint32_t>(i);
  };
  auto kth_d2 = [&] {
    const auto bits = static_cast<std::uint32_t>(best[kk - 1] >> 32);
    float d;
    std::memcpy(&d, &bits, sizeof d);
    return d;
  };
#if defined(__AVX2__)
  // Up to 32 keys (8 vectors of 4) the insertion has no data-dependent branch: every vector
  // up to the list's end is rewritten as blend(L, blend(S, key, S > key), L > key), where S is
  // L moved up one slot (its first slot the previous vector's last), so that every key above
  // the new one moves up and the new one lands at its rank. Slots past count hold kEmpty (every
  // key ranks before it). The element-by-element loop below mispredicted its exit on most of
  // the ~60 insertions a query at k = 32.
  constexpr std::uint64_t kEmpty = ~std::uint64_t{0} >> 1;  // above every key, signed-positive
  const bool vector_insert = kk <= 32;
  if (vector_insert)
    for (int j = 0; j < (kk + 3) / 4 * 4; ++j) best[j] = kEmpty;
#endif
  auto insert = [&](std::uint64_t key) {
    if (count == kk && !(key < best[kk - 1])) return;
#if defined(__AVX2__)
    if (vector_insert) {
      const __m256i vk = _mm256_set1_epi64x(static_cast<long long>(key));
      const int vectors = (std::min(count + 1, kk) + 3) / 4;  // the list after it
      __m256i carry = _mm256_set1_epi64x(-1);  // below every key: slot 0 takes the new key
      for (int v = 0; v < vectors; ++v) {
        auto* slot = reinterpret_cast<__m256i*>(best + 4 * v);
        const __m256i list = _mm256_loadu_si256(slot);
        const __m256i up = _mm256_blend_epi32(_mm256_permute4x64_epi64(list, 0x90), carry, 0x03);
        const __m256i moved = _mm256_blendv_epi8(vk, up, _mm256_cmpgt_epi64(up, vk));
        _mm256_storeu_si256(slot, _mm256_blendv_epi8(list, moved, _mm256_cmpgt_epi64(list, vk)));
        carry = _mm256_permute4x64_epi64(list, 0xff);
      }
      if (count < kk) ++count;
      return;
    }
#endif
    int at = count < kk ? count++ : kk - 1;
    for (; at > 0 && key < best[at - 1]; --at) best[at] = best[at - 1];
    best[at] = key;
  };
  const float* sorted_x = sorted_coords_.data();
  const float* sorted_y = sorted_x + coord_stride_;
  const float* sorted_z = sorted_y + coord_stride_;
  const std::int32_t* sorted_idx = sorted_idx_.data();
  // The sorted points [s0, s1), in order. Each distance is kernels::squared_distance's formula
  // (query minus point, (dx*dx + dy*dy) + dz*dz; no FMA in this file), so both paths give the
  // same d2, bit for bit.
#if defined(__AVX2__)
  // Eight at a time; a lane goes on to insert() unless its d2 exceeds the kk-th best at the
  // vector's start. The kk-th best only falls within the vector, so a lane dropped here is one
  // insert() would drop too, and the lanes that pass go through it in order: the same list as
  // one at a time. (NaN passes the filter, as it reached insert() one at a time.)
  const __m256 qx = _mm256_set1_ps(q[0]), qy = _mm256_set1_ps(q[1]), qz = _mm256_set1_ps(q[2]);
  auto scan = [&](std::int32_t s0, std::int32_t s1) {
    for (std::int32_t s = s0; s < s1; s += 8) {
      const __m256 dx = _mm256_sub_ps(qx, _mm256_loadu_ps(sorted_x + s));
      const __m256 dy = _mm256_sub_ps(qy, _mm256_loadu_ps(sorted_y + s));
      const __m256 dz = _mm256_sub_ps(qz, _mm256_loadu_ps(sorted_z + s));
      const __m256 d = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                                     _mm256_mul_ps(dz, dz));
      const float limit = count == kk ? kth_d2() : std::numeric_limits<float>::infinity();
      auto lanes = static_cast<unsigned>(
          _mm256_movemask_ps(_mm256_cmp_ps(d, _mm256_set1_ps(limit), _CMP_NGT_UQ)));
      if (s1 - s < 8) lanes &= (1u << static_cast<unsigned>(s1 - s)) - 1u;  // past the range
      if (lanes == 0) continue;
      alignas(32) float dv[8];
      _mm256_store_ps(dv, d);
      for (; lanes != 0; lanes &= lanes - 1) {
        const int lane = __builtin_ctz(lanes);
        insert(key_of(dv[lane], sorted_idx[s + lane]));
      }
    }
  };
#else
  auto scan = [&](std::int32_t s0, std::int32_t s1) {
    for (std::int32_t s = s0; s < s1; ++s) {
      const float dx = q[0] - sorted_x[s], dy = q[1] - sorted_y[s], dz = q[2] - sorted_z[s];
      insert(key_of((dx * dx + dy * dy) + dz * dz, sorted_idx[s]));
    }
  };
#endif
  const auto gx = static_cast<std::size_t>(g_[0]), gy = static_cast<std::size_t>(g_[1]);
  auto cell_index = [&](int x, int y, int z) {
    return (static_cast<std::size_t>(z) * gy + static_cast<std::size_t>(y)) * gx +
           static_cast<std::size_t>(x);
  };
  // A row (y, z) of cells wholly farther than the kk-th best is not read (its nearest face is
  // beyond it). The gaps carry the binning margin (cell_gap) and d2 a relative one, so no tie can
  // hide in a skipped row. (Cutting the rows' x ranges the same way was measured: slower, a
  // square root per row for the few cells it drops.)
  auto row_beyond = [&](int y, int z) {
    if (count < kk) return false;
    const double gap_y = cell_gap(q[1], min_[1], cell_, y);
    const double gap_z = cell_gap(q[2], min_[2], cell_, z);
    return (gap_y * gap_y + gap_z * gap_z) * (1.0 - 1e-5) > static_cast<double>(kth_d2());
  };
  const int c[3] = {bin(q, 0), bin(q, 1), bin(q, 2)};
  const double inf = std::numeric_limits<double>::infinity();
  for (int r = 0;; ++r) {
    // Shell r: the cells at Chebyshev distance exactly r from c, clipped to the grid.
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::max(c[a] - r, 0);
      hi[a] = std::min(c[a] + r, g_[a] - 1);
    }
    for (int z = lo[2]; z <= hi[2]; ++z) {
      const bool z_face = z == c[2] - r || z == c[2] + r;
      for (int y = lo[1]; y <= hi[1]; ++y) {
        if (row_beyond(y, z)) continue;
        const bool yz_face = z_face || y == c[1] - r || y == c[1] + r;
        if (yz_face) {  // the whole row lies on the shell: one contiguous range of points
          scan(cell_start_[cell_index(lo[0], y, z)], cell_start_[cell_index(hi[0], y, z) + 1]);
        } else {  // interior row: only its two ends lie on the shell
          if (c[0] - r >= 0) {
            const auto e = cell_index(c[0] - r, y, z);
            scan(cell_start_[e], cell_start_[e + 1]);
          }
          if (r > 0 && c[0] + r < g_[0]) {
            const auto e = cell_index(c[0] + r, y, z);
            scan(cell_start_[e], cell_start_[e + 1]);
          }
        }
      }
    }
    // Lower bound on the distance of every point outside the visited cube of cells.
    double bound = inf;
    for (int a = 0; a < 3; ++a) {
      const double qa = q[a], origin = min_[a], size = cell_;
      if (c[a] - r > 0) bound = std::min(bound, qa - (origin + (c[a] - r) * size));
      if (c[a] + r < g_[a] - 1) bound = std::min(bound, (origin + (c[a] + r + 1) * size) - qa);
    }
    if (bound == inf) break;  // every cell visited
    // Done when the k-th best is strictly closer than anything outside. Points are binned in
    // float arithmetic, so a cell boundary is known to ~1e-5 m only: shrink the bound by 1e-4 m,
    // and keep a relative margin on d2 (>> a few ulp) so equal-distance ties cannot hide outside.
    const double safe = bound - 1e-4;
    if (count == kk && safe > 0 && static_cast<double>(kth_d2()) < safe * safe * (1.0 - 1e-5))
      break;
  }
  for (int j = 0; j < kk; ++j) out_idx[j] = static_cast<std::int32_t>(best[j] & 0xffffffffu);
  for (int j = kk; j < k; ++j) out_idx[j] = out_idx[0];  // k > n: pad with the nearest
}

void GridKnn::search(std::int32_t* out_idx, const float* queries, int m, int k,
                     int num_threads) const {
  if (n_ < 1) throw std::invalid_argument("dslo::kernels::GridKnn::search: no points bound");
  if (m < 0 || k < 1 || k > kMaxK)
    throw std::invalid_argument(
        "dslo::kernels::GridKnn::search: need m >= 0 and 1 <= k <= " + std::to_string(kMaxK) +
        ", got m = " + std::to_string(m) + ", k = " + std::to_string(k));
  // Small searches stay on the calling thread: a parallel region costs more than they do.
  const int threads = m * k >= 2048 ? num_threads : 1;
  parallel_for(m, threads, [&](int i, int /*thread*/) {
    search_one(out_idx + sz(i) * sz(k), queries + 3 * sz(i), k);
  });
}

void knn_reference(Index* out_idx, float* out_d2, const float* queries, int m, const float* xyz,
                   int n, int k) {
  if (n < 1 || m < 0 || k < 1)
    throw std::invalid_argument("dslo::kernels::knn_reference: bad sizes");
  std::vector<std::pair<float, Index>> all(sz(n));
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < n; ++j)
      all[sz(j)] = {squared_distance(&queries[3 * sz(i)], &xyz[3 * sz(j)]), j};
    std::sort(all.begin(), all.end());  // pair order: d2, then index
    for (int j = 0; j < k; ++j) {
      const auto& pick = all[sz(j < n ? j : 0)];
      out_idx[sz(i) * sz(k) + sz(j)] = pick.second;
      if (out_d2 != nullptr) out_d2[sz(i) * sz(k) + sz(j)] = pick.first;
    }
  }
}

}  // namespace dslo::kernels
