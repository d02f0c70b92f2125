// Farthest point sampling. Compiled with -ffp-contract=off (see CMakeLists.txt).
#include "kernels/fps.hpp"

#if defined(__AVX2__)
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

#if defined(__AVX2__)
// A vector chunk update's best: the lanes' winners (d2, index) combined by (value desc, index
// asc), then the scalar tail [j0, hi), whose indices are above every lane's.
Candidate combine_lanes(const float* lane_d2, const Index* lane_idx, int lanes, int lo,
                        float* min_d2, const float* xs, const float* ys, const float* zs, int j0,
                        int hi, float px, float py, float pz) {
  Candidate best{-1.f, lo};
  for (int l = 0; l < lanes; ++l) {
    const Candidate c{lane_d2[l], lane_idx[l]};
    if (better(c, best)) best = c;
  }
  if (j0 < hi) {
    const Candidate tail = update_chunk_generic(min_d2, xs, ys, zs, j0, hi, px, py, pz);
    if (tail.d2 > best.d2) best = tail;
  }
  return best;
}
#endif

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
  return combine_lanes(d2s, ids, kLanes, lo, min_d2, xs, ys, zs, j0, hi, px, py, pz);
}
#elif defined(__AVX2__)
// AVX2 form (a machine without AVX-512, or a portable x86-64-v3 build): the same arithmetic,
// eight lanes per instruction. Each lane keeps its first maximum as kLanes lanes do, so the
// combined winner is the same lowest-index maximum. Without it the generic loop ran the
// 8192 -> 2048 FPS in 4.6 ms on a Zen 3 core (bench/PROFILE.md section 15).
Candidate update_chunk(float* min_d2, const float* xs, const float* ys, const float* zs, int lo,
                       int hi, float px, float py, float pz) {
  constexpr int kAvx2Lanes = 8;
  const __m256 vx = _mm256_set1_ps(px), vy = _mm256_set1_ps(py), vz = _mm256_set1_ps(pz);
  __m256 lane_d2 = _mm256_set1_ps(-1.f);
  __m256i lane_idx = _mm256_set1_epi32(lo);
  __m256i idx = _mm256_add_epi32(_mm256_set1_epi32(lo), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  const __m256i step = _mm256_set1_epi32(kAvx2Lanes);
  int j0 = lo;
  for (; j0 + kAvx2Lanes <= hi; j0 += kAvx2Lanes) {
    const __m256 dx = _mm256_sub_ps(_mm256_loadu_ps(xs + j0), vx);
    const __m256 dy = _mm256_sub_ps(_mm256_loadu_ps(ys + j0), vy);
    const __m256 dz = _mm256_sub_ps(_mm256_loadu_ps(zs + j0), vz);
    const __m256 d2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                                    _mm256_mul_ps(dz, dz));
    // std::min(old, d2) as a blend: (d2 < old) ? d2 : old.
    const __m256 old = _mm256_loadu_ps(min_d2 + j0);
    const __m256 md = _mm256_blendv_ps(old, d2, _mm256_cmp_ps(d2, old, _CMP_LT_OQ));
    _mm256_storeu_ps(min_d2 + j0, md);
    const __m256 gt = _mm256_cmp_ps(md, lane_d2, _CMP_GT_OQ);
    lane_d2 = _mm256_blendv_ps(lane_d2, md, gt);
    lane_idx = _mm256_castps_si256(
        _mm256_blendv_ps(_mm256_castsi256_ps(lane_idx), _mm256_castsi256_ps(idx), gt));
    idx = _mm256_add_epi32(idx, step);
  }
  alignas(32) float d2s[kAvx2Lanes];
  alignas(32) Index ids[kAvx2Lanes];
  _mm256_store_ps(d2s, lane_d2);
  _mm256_store_si256(reinterpret_cast<__m256i*>(ids), lane_idx);
  return combine_lanes(d2s, ids, kAvx2Lanes, lo, min_d2, xs, ys, zs, j0, hi, px, py, pz);
}
#else
Candidate update_chunk(float* min_d2, const float* xs, const float* ys, const float* zs, int lo,
                       int hi, float px, float py, float pz) {
  return update_chunk_generic(min_d2, xs, ys, zs, lo, hi, px, py, pz);
}
#endif

// bound[b] = (ex * ex + ey * ey) + ez * ez for blocks [0, count), e = max(lo - p, p - hi, 0)
// per axis: the float32 lower bound of a pick's distance to each block's box.
void box_bounds(float* bound, const float* const lo[3], const float* const hi[3], int count,
                float px, float py, float pz) {
  int b = 0;
#if defined(__AVX2__)
  // max_ps differs from std::max only in the sign of a zero, which squaring removes.
  const __m256 p[3] = {_mm256_set1_ps(px), _mm256_set1_ps(py), _mm256_set1_ps(pz)};
  const __m256 zero = _mm256_setzero_ps();
  for (; b + 8 <= count; b += 8) {
    __m256 e[3];
    for (int a = 0; a < 3; ++a) {
      const __m256 below = _mm256_sub_ps(_mm256_loadu_ps(lo[a] + b), p[a]);
      const __m256 above = _mm256_sub_ps(p[a], _mm256_loadu_ps(hi[a] + b));
      e[a] = _mm256_max_ps(_mm256_max_ps(below, above), zero);
    }
    _mm256_storeu_ps(bound + b, _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(e[0], e[0]),
                                                            _mm256_mul_ps(e[1], e[1])),
                                              _mm256_mul_ps(e[2], e[2])));
  }
#endif
  const float q[3] = {px, py, pz};
  for (; b < count; ++b) {
    float e[3];
    for (int a = 0; a < 3; ++a) e[a] = std::max(std::max(lo[a][b] - q[a], q[a] - hi[a][b]), 0.f);
    bound[b] = (e[0] * e[0] + e[1] * e[1]) + e[2] * e[2];
  }
}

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
// fps()'s `picked`: published every this many picks (and at the end). A release store is a plain
// store on x86; publishing less often keeps the waiting reader's polls off the writer's line.
constexpr int kPublishEvery = 8;

inline void put_int(float* slot, int v) { std::memcpy(slot, &v, sizeof v); }
inline int get_int(const float* slot) {
  int v;
  std::memcpy(&v, slot, sizeof v);
  return v;
}

void fps_blocked(Index* out_idx, const float* xyz, int n, int m, float* workspace, float* out_xyz,
                 std::atomic<int>* picked) {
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
    box_bounds(bound, lo, hi, B, px, py, pz);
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
    if (out_xyz != nullptr)
      std::copy_n(xyz + 3 * static_cast<std::size_t>(last), 3, out_xyz + 3 * s);
    if (picked != nullptr && (s + 1) % kPublishEvery == 0)
      picked->store(s + 1, std::memory_order_release);
  }
}

}  // namespace

void fps(Index* out_idx, const float* xyz, int n, int m, float* workspace, int num_threads,
         float* out_xyz, std::atomic<int>* picked) {
  (void)num_threads;  // serial by design, see fps.hpp
  if (n < 1 || m < 0) throw std::invalid_argument("dslo::kernels::fps: need n >= 1 and m >= 0");
  if (n >= kMaxPoints) {
    throw std::invalid_argument("dslo::kernels::fps: n = " + std::to_string(n) + " >= 2^24 points");
  }
  if (m > 0) {
    out_idx[0] = 0;
    if (out_xyz != nullptr) std::copy_n(xyz, 3, out_xyz);
    fps_blocked(out_idx, xyz, n, m, workspace, out_xyz, picked);
  }
  if (picked != nullptr) picked->store(m, std::memory_order_release);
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
