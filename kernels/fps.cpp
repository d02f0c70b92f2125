// Farthest point sampling. Compiled with -ffp-contract=off (see CMakeLists.txt).
#include "kernels/fps.hpp"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/distance.hpp"

namespace dslo::kernels {
namespace {

// Lanes of the per-chunk argmax. Each lane l sees the indices lo + l, lo + l + kLanes, ... in
// increasing order and keeps its first maximum (strict >), so the lane winners combined by
// (value desc, index asc) give exactly the chunk's lowest-index maximum. The fixed-width lane
// loop is what lets the compiler keep the running maxima in vector registers.
constexpr int kLanes = 16;

// The blocked path stores original indices as exact floats.
constexpr int kMaxPoints = 1 << 24;

struct Candidate {
  float d2;
  Index idx;
};

// Strictly better under the FPS rule: larger min_d2, then lower index.
inline bool better(const Candidate& a, const Candidate& b) {
  return a.d2 > b.d2 || (a.d2 == b.d2 && a.idx < b.idx);
}

// Updates min_d2[lo, hi) with the distances to pick (px, py, pz) and returns the chunk's best.
Candidate update_chunk_generic(float* min_d2, const float* xs, const float* ys, const float* zs,
                               int lo, int hi, float px, float py, float pz) {
  float lane_d2[kLanes];
  Index lane_idx[kLanes];
  for (int l = 0; l < kLanes; ++l) {
    lane_d2[l] = -1.f;  // below every distance, so each lane's first point replaces it
    lane_idx[l] = lo;
  }
  int j0 = lo;
  for (; j0 + kLanes <= hi; j0 += kLanes) {
    for (int l = 0; l < kLanes; ++l) {
      const int j = j0 + l;
      const float dx = xs[j] - px;
      const float dy = ys[j] - py;
      const float dz = zs[j] - pz;
      const float d2 = (dx * dx + dy * dy) + dz * dz;
      const float md = std::min(min_d2[j], d2);
      min_d2[j] = md;
      const bool gt = md > lane_d2[l];
      lane_d2[l] = gt ? md : lane_d2[l];
      lane_idx[l] = gt ? j : lane_idx[l];
    }
  }
  Candidate best{-1.f, lo};
  for (int l = 0; l < kLanes; ++l) {
    const Candidate c{lane_d2[l], lane_idx[l]};
    if (better(c, best)) best = c;
  }
  for (int j = j0; j < hi; ++j) {  // tail: indices above every lane's, so strict > suffices
    const float dx = xs[j] - px;
    const float dy = ys[j] - py;
    const float dz = zs[j] - pz;
    const float d2 = (dx * dx + dy * dy) + dz * dz;
    const float md = std::min(min_d2[j], d2);
    min_d2[j] = md;
    if (md > best.d2) best = Candidate{md, j};
  }
  return best;
}

#if defined(__AVX512F__)
// AVX-512 form of update_chunk_generic(): the same arithmetic, sixteen lanes per instruction
// (separate multiply and add instructions, so the rounding is the scalar formula's), with the
// lane maxima and their indices kept in registers.
Candidate update_chunk(float* min_d2, const float* xs, const float* ys, const float* zs, int lo,
                       int hi, float px, float py, float pz) {
  const __m512 vx = _mm512_set1_ps(px), vy = _mm512_set1_ps(py), vz = _mm512_set1_ps(pz);
  __m512 lane_d2 = _mm512_set1_ps(-1.f);
  __m512i lane_idx = _mm512_set1_epi32(lo);
  __m512i idx =
      _mm512_add_epi32(_mm512_set1_epi32(lo),
                       _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
  const __m512i step = _mm512_set1_epi32(kLanes);
  int j0 = lo;
  for (; j0 + kLanes <= hi; j0 += kLanes) {
    const __m512 dx = _mm512_sub_ps(_mm512_loadu_ps(xs + j0), vx);
    const __m512 dy = _mm512_sub_ps(_mm512_loadu_ps(ys + j0), vy);
    const __m512 dz = _mm512_sub_ps(_mm512_loadu_ps(zs + j0), vz);
    const __m512 d2 = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                                    _mm512_mul_ps(dz, dz));
    // std::min(old, d2) as a blend: (d2 < old) ? d2 : old (and no _mm512_min_ps, which makes
    // GCC 12 warn about its own undefined-vector idiom).
    const __m512 old = _mm512_loadu_ps(min_d2 + j0);
    const __m512 md = _mm512_mask_mov_ps(old, _mm512_cmp_ps_mask(d2, old, _CMP_LT_OQ), d2);
    _mm512_storeu_ps(min_d2 + j0, md);
    const __mmask16 gt = _mm512_cmp_ps_mask(md, lane_d2, _CMP_GT_OQ);
    lane_d2 = _mm512_mask_mov_ps(lane_d2, gt, md);
    lane_idx = _mm512_mask_mov_epi32(lane_idx, gt, idx);
    idx = _mm512_add_epi32(idx, step);
  }
  alignas(64) float d2s[kLanes];
  alignas(64) Index ids[kLanes];
  _mm512_store_ps(d2s, lane_d2);
  _mm512_store_si512(reinterpret_cast<__m512i*>(ids), lane_idx);
  Candidate best{-1.f, lo};
  for (int l = 0; l < kLanes; ++l) {
    const Candidate c{d2s[l], ids[l]};
    if (better(c, best)) best = c;
  }
  if (j0 < hi) {  // tail: indices above every lane's
    const Candidate tail = update_chunk_generic(min_d2, xs, ys, zs, j0, hi, px, py, pz);
    if (tail.d2 > best.d2) best = tail;
  }
  return best;
}
#else
Candidate update_chunk(float* min_d2, const float* xs, const float* ys, const float* zs, int lo,
                       int hi, float px, float py, float pz) {
  return update_chunk_generic(min_d2, xs, ys, zs, lo, hi, px, py, pz);
}
#endif

// Spatially blocked serial FPS. The points are counting-sorted into a G x G grid of blocks
// over the two widest axes (stable, so inside a block positions follow the original index),
// each block keeps its bounding box and its current best (largest min_d2, first position). A
// pick can only lower min_d2 inside a block when the float32 lower bound of its distance to
// the block's box is below the block's largest min_d2; since float subtraction, squaring and
// addition are monotone, that bound never exceeds any computed d2 to a point in the box, so a
// skipped block is one whose every min_d2 would stay exactly as it is. Later picks lower
// min_d2 only near themselves, so most blocks are skipped and a pick costs a few blocks plus
// one pass over the block table, instead of all n points.
//
// Workspace (floats): xs, ys, zs, min_d2 (n each, block order); the original index of each
// position (n, int32 bits stored with memcpy); per block lo[3], hi[3], best_d2, bound, begin
// (int32 bits) and the original index of the block's best (an exact float: n < 2^24).
constexpr int kPointsPerBlock = 64;

inline void put_int(float* slot, int v) { std::memcpy(slot, &v, sizeof v); }
inline int get_int(const float* slot) {
  int v;
  std::memcpy(&v, slot, sizeof v);
  return v;
}

void fps_blocked(Index* out_idx, const float* xyz, int n, int m, float* workspace) {
  // Grid: G x G blocks, G = ceil(sqrt(n / 64)); G * G <= n / 32 + 2 = fps_max_blocks(n).
  const int G =
      std::max(1, static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n) / kPointsPerBlock))));
  const int B = G * G;
  const auto un = static_cast<std::size_t>(n);
  const auto ub = static_cast<std::size_t>(fps_max_blocks(n));
  float* xs = workspace;
  float* ys = xs + un;
  float* zs = ys + un;
  float* min_d2 = zs + un;
  float* orig = min_d2 + un;  // int32 bits
  float* lo[3] = {orig + un, orig + un + ub, orig + un + 2 * ub};
  float* hi[3] = {lo[2] + ub, lo[2] + 2 * ub, lo[2] + 3 * ub};
  float* best_d2 = hi[2] + ub;
  float* bound = best_d2 + ub;
  float* begin = bound + ub;         // int32 bits, B + 1 entries
  float* best_idx = begin + ub + 1;  // original index of each block's best, as an exact float;
                                     // int32 bits while it serves as the fill cursor below

  // The two widest axes of the set's bounding box span the grid.
  float box_lo[3], box_hi[3];
  for (int a = 0; a < 3; ++a) box_lo[a] = box_hi[a] = xyz[a];
  for (std::size_t i = 1; i < un; ++i) {
    for (int a = 0; a < 3; ++a) {
      box_lo[a] = std::min(box_lo[a], xyz[3 * i + a]);
      box_hi[a] = std::max(box_hi[a], xyz[3 * i + a]);
    }
  }
  int narrow = 0;
  for (int a = 1; a < 3; ++a) {
    if (box_hi[a] - box_lo[a] < box_hi[narrow] - box_lo[narrow]) narrow = a;
  }
  const int a0 = narrow == 0 ? 1 : 0, a1 = narrow == 2 ? 1 : 2;
  const float ext0 = box_hi[a0] - box_lo[a0], ext1 = box_hi[a1] - box_lo[a1];
  const float inv0 = ext0 > 0.f ? static_cast<float>(G) / ext0 : 0.f;
  const float inv1 = ext1 > 0.f ? static_cast<float>(G) / ext1 : 0.f;
  auto cell_of = [&](std::size_t i) {
    const int c0 =
        std::min(G - 1, std::max(0, static_cast<int>((xyz[3 * i + a0] - box_lo[a0]) * inv0)));
    const int c1 =
        std::min(G - 1, std::max(0, static_cast<int>((xyz[3 * i + a1] - box_lo[a1]) * inv1)));
    return c0 * G + c1;
  };

  // Stable counting sort of the points into their blocks.
  for (int b = 0; b <= B; ++b) put_int(begin + b, 0);
  for (std::size_t i = 0; i < un; ++i) {
    const int c = cell_of(i);
    put_int(begin + c + 1, get_int(begin + c + 1) + 1);
  }
  for (int b = 0; b < B; ++b) {
    put_int(begin + b + 1, get_int(begin + b + 1) + get_int(begin + b));
    put_int(best_idx + b, get_int(begin + b));
  }
  for (std::size_t i = 0; i < un; ++i) {
    const int c = cell_of(i);
    const int pos = get_int(best_idx + c);
    put_int(best_idx + c, pos + 1);
    xs[pos] = xyz[3 * i];
    ys[pos] = xyz[3 * i + 1];
    zs[pos] = xyz[3 * i + 2];
    min_d2[pos] = std::numeric_limits<float>::infinity();
    put_int(orig + pos, static_cast<int>(i));
  }
  for (int b = 0; b < B; ++b) {
    const int b0 = get_int(begin + b), b1 = get_int(begin + b + 1);
    for (int a = 0; a < 3; ++a) {
      lo[a][b] = std::numeric_limits<float>::infinity();
      hi[a][b] = -std::numeric_limits<float>::infinity();
    }
    for (int j = b0; j < b1; ++j) {
      const float p[3] = {xs[j], ys[j], zs[j]};
      for (int a = 0; a < 3; ++a) {
        lo[a][b] = std::min(lo[a][b], p[a]);
        hi[a][b] = std::max(hi[a][b], p[a]);
      }
    }
    // An empty block's best is below every distance: never picked, always skipped.
    best_d2[b] = b1 > b0 ? std::numeric_limits<float>::infinity() : -1.f;
    best_idx[b] = b1 > b0 ? static_cast<float>(get_int(orig + b0)) : 0.f;
  }

  Index last = 0;
  for (int s = 1; s < m; ++s) {
    const float px = xyz[3 * static_cast<std::size_t>(last)];
    const float py = xyz[3 * static_cast<std::size_t>(last) + 1];
    const float pz = xyz[3 * static_cast<std::size_t>(last) + 2];
    // Box bounds of every block (a vectorisable pass): e = max(lo - p, p - hi, 0) per axis.
    for (int b = 0; b < B; ++b) {
      const float ex = std::max(std::max(lo[0][b] - px, px - hi[0][b]), 0.f);
      const float ey = std::max(std::max(lo[1][b] - py, py - hi[1][b]), 0.f);
      const float ez = std::max(std::max(lo[2][b] - pz, pz - hi[2][b]), 0.f);
      bound[b] = (ex * ex + ey * ey) + ez * ez;
    }
    for (int b = 0; b < B; ++b) {
      if (bound[b] < best_d2[b]) {  // else no min_d2 of the block can change
        const Candidate c = update_chunk(min_d2, xs, ys, zs, get_int(begin + b),
                                         get_int(begin + b + 1), px, py, pz);
        best_d2[b] = c.d2;
        best_idx[b] = static_cast<float>(get_int(orig + c.idx));  // exact: n < 2^24
      }
    }
    // The global pick over the block bests, by (largest d2, lowest original index), in lanes
    // the compiler keeps in vector registers (blocks are not in index order: compare both).
    float lane_d2[kLanes], lane_idx[kLanes];
    for (int l = 0; l < kLanes; ++l) {
      lane_d2[l] = -2.f;
      lane_idx[l] = 0.f;
    }
    int b0 = 0;
    for (; b0 + kLanes <= B; b0 += kLanes) {
      for (int l = 0; l < kLanes; ++l) {
        const float d = best_d2[b0 + l], i = best_idx[b0 + l];
        const bool gt = d > lane_d2[l] || (d == lane_d2[l] && i < lane_idx[l]);
        lane_d2[l] = gt ? d : lane_d2[l];
        lane_idx[l] = gt ? i : lane_idx[l];
      }
    }
    Candidate best{-2.f, 0};
    for (int l = 0; l < kLanes; ++l) {
      const Candidate c{lane_d2[l], static_cast<Index>(lane_idx[l])};
      if (better(c, best)) best = c;
    }
    for (; b0 < B; ++b0) {
      const Candidate c{best_d2[b0], static_cast<Index>(best_idx[b0])};
      if (better(c, best)) best = c;
    }
    last = best.idx;
    out_idx[s] = last;
  }
}

}  // namespace

void fps(Index* out_idx, const float* xyz, int n, int m, float* workspace, int num_threads) {
  (void)num_threads;  // serial by design, see fps.hpp
  if (n < 1 || m < 0) throw std::invalid_argument("dslo::kernels::fps: need n >= 1 and m >= 0");
  if (n >= kMaxPoints) {
    throw std::invalid_argument("dslo::kernels::fps: n = " + std::to_string(n) + " >= 2^24 points");
  }
  if (m == 0) return;
  out_idx[0] = 0;
  fps_blocked(out_idx, xyz, n, m, workspace);
}

void fps_reference(Index* out_idx, const float* xyz, int n, int m) {
  if (n < 1 || m < 0) throw std::invalid_argument("dslo::kernels::fps_reference: bad sizes");
  std::vector<float> min_d2(static_cast<std::size_t>(n), std::numeric_limits<float>::infinity());
  Index last = 0;
  for (int s = 0; s < m; ++s) {
    if (s > 0) {
      // Update by the previous pick, then take the largest min_d2, lowest index on ties.
      Index best = 0;
      for (int j = 0; j < n; ++j) {
        min_d2[j] = std::min(min_d2[j], squared_distance(&xyz[3 * j], &xyz[3 * last]));
        if (min_d2[j] > min_d2[best]) best = j;
      }
      last = best;
    }
    out_idx[s] = last;
  }
}

}  // namespace dslo::kernels
