// Farthest point sampling. Compiled with -ffp-contract=off (see CMakeLists.txt).
#include "kernels/fps.hpp"

#include <omp.h>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <vector>

#include "kernels/distance.hpp"

namespace dslo::kernels {
namespace {

// Lanes of the per-chunk argmax. Each lane l sees the indices lo + l, lo + l + kLanes, ... in
// increasing order and keeps its first maximum (strict >), so the lane winners combined by
// (value desc, index asc) give exactly the chunk's lowest-index maximum. The fixed-width lane
// loop is what lets the compiler keep the running maxima in vector registers.
constexpr int kLanes = 16;

// Below this many points per thread a pick is cheaper than the barrier it would cost: one
// AVX-512 pick over 8192 points is ~1.5 us of work. Measured on the shared 2-core development
// machine (bench "fps 8192 -> 2048"): the serial kernel 3 ms of CPU; the same split over two
// threads with one barrier per pick (threshold lowered for the experiment) 84-98 ms wall.
constexpr int kMinPointsPerThread = 32768;

struct Candidate {
  float d2;
  Index idx;
};

// Strictly better under the FPS rule: larger min_d2, then lower index.
inline bool better(const Candidate& a, const Candidate& b) {
  return a.d2 > b.d2 || (a.d2 == b.d2 && a.idx < b.idx);
}

// Updates min_d2[lo, hi) with the distances to pick (px, py, pz) and returns the chunk's best.
Candidate update_chunk_generic(float* min_d2, const float* xs, const float* ys, const float* zs, int lo,
                       int hi, float px, float py, float pz) {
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
  __m512i idx = _mm512_add_epi32(_mm512_set1_epi32(lo),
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

}  // namespace

void fps(Index* out_idx, const float* xyz, int n, int m, float* workspace, int num_threads) {
  if (n < 1 || m < 0) throw std::invalid_argument("dslo::kernels::fps: need n >= 1 and m >= 0");
  if (m == 0) return;
  float* xs = workspace;
  float* ys = xs + n;
  float* zs = ys + n;
  float* min_d2 = zs + n;
  for (int i = 0; i < n; ++i) {
    xs[i] = xyz[3 * i];
    ys[i] = xyz[3 * i + 1];
    zs[i] = xyz[3 * i + 2];
    min_d2[i] = std::numeric_limits<float>::infinity();
  }
  out_idx[0] = 0;
  const int threads = std::max(1, std::min(resolve_threads(num_threads), n / kMinPointsPerThread));
  if (threads == 1) {
    Index last = 0;
    for (int s = 1; s < m; ++s) {
      last = update_chunk(min_d2, xs, ys, zs, 0, n, xs[last], ys[last], zs[last]).idx;
      out_idx[s] = last;
    }
    return;
  }
  // One region for all picks. partial[parity][t]: thread t's chunk winner for pick s, double
  // buffered by s % 2 so a single barrier per pick suffices (a thread can run at most one pick
  // ahead of the slowest reader). Every thread combines the partials itself, in thread order.
  constexpr int kMaxThreads = 256;
  struct alignas(64) Slot {
    Candidate c;
  };
  static_assert(sizeof(Slot) == 64, "one cache line per slot");
  Slot partial[2][kMaxThreads];
  const int used = std::min(threads, kMaxThreads);
#pragma omp parallel num_threads(used)
  {
    const int t = omp_get_thread_num();
    const int nt = omp_get_num_threads();  // may be fewer than requested
    const int lo = static_cast<int>(static_cast<long long>(n) * t / nt);
    const int hi = static_cast<int>(static_cast<long long>(n) * (t + 1) / nt);
    Index last = 0;
    for (int s = 1; s < m; ++s) {
      partial[s & 1][t].c = update_chunk(min_d2, xs, ys, zs, lo, hi, xs[last], ys[last], zs[last]);
#pragma omp barrier
      Candidate best = partial[s & 1][0].c;
      for (int u = 1; u < nt; ++u) {
        if (better(partial[s & 1][u].c, best)) best = partial[s & 1][u].c;
      }
      last = best.idx;
      if (t == 0) out_idx[s] = last;
    }
  }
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
