// Ball query. Compiled with -ffp-contract=off (kernels/CMakeLists.txt): the distances select.
#include "kernels/ball_query.hpp"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <limits>
#include <stdexcept>

#include "kernels/distance.hpp"
#include "kernels/parallel.hpp"

namespace dslo::kernels {

void BallQuery::reserve(int max_n) {
  xs_.reserve(sz(max_n));
  ys_.reserve(sz(max_n));
  zs_.reserve(sz(max_n));
}

void BallQuery::set_points(const float* xyz, int n) {
  if (n < 1) throw std::invalid_argument("dslo::kernels::BallQuery::set_points: empty point set");
  n_ = n;
  xs_.resize(sz(n));
  ys_.resize(sz(n));
  zs_.resize(sz(n));
  for (std::size_t i = 0; i < sz(n); ++i) {
    xs_[i] = xyz[3 * i];
    ys_[i] = xyz[3 * i + 1];
    zs_[i] = xyz[3 * i + 2];
  }
}

#if defined(__AVX512F__)
namespace {
// Squared distances of the query to points b..b+15 (lanes outside `valid` are 0), with separate
// multiply and add instructions: the rounding of squared_distance().
inline __m512 d2_block16(__m512 qx, __m512 qy, __m512 qz, const float* xs, const float* ys,
                         const float* zs, __mmask16 valid) {
  const __m512 dx = _mm512_sub_ps(qx, _mm512_maskz_loadu_ps(valid, xs));
  const __m512 dy = _mm512_sub_ps(qy, _mm512_maskz_loadu_ps(valid, ys));
  const __m512 dz = _mm512_sub_ps(qz, _mm512_maskz_loadu_ps(valid, zs));
  return _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                       _mm512_mul_ps(dz, dz));
}
inline __mmask16 lanes(int len) {
  return static_cast<__mmask16>(len >= 16 ? 0xFFFFu : (1u << len) - 1u);
}
}  // namespace

int BallQuery::members(const float* q, float r2, int k, Index* row) const {
  const __m512 qx = _mm512_set1_ps(q[0]), qy = _mm512_set1_ps(q[1]), qz = _mm512_set1_ps(q[2]);
  const __m512 vr2 = _mm512_set1_ps(r2);
  int found = 0;
  for (int b = 0; b < n_ && found < k; b += 16) {
    const __mmask16 valid = lanes(n_ - b);
    const __m512 d2 = d2_block16(qx, qy, qz, &xs_[sz(b)], &ys_[sz(b)], &zs_[sz(b)], valid);
    unsigned hits = _mm512_mask_cmp_ps_mask(valid, d2, vr2, _CMP_LE_OQ);
    while (hits != 0 && found < k) {  // members in increasing index order
      row[found++] = b + __builtin_ctz(hits);
      hits &= hits - 1;
    }
  }
  return found;
}

Index BallQuery::nearest(const float* q) const {
  const __m512 qx = _mm512_set1_ps(q[0]), qy = _mm512_set1_ps(q[1]), qz = _mm512_set1_ps(q[2]);
  alignas(64) float d[16];
  float best = std::numeric_limits<float>::infinity();
  Index best_i = 0;
  for (int b = 0; b < n_; b += 16) {
    const __mmask16 valid = lanes(n_ - b);
    _mm512_store_ps(d, d2_block16(qx, qy, qz, &xs_[sz(b)], &ys_[sz(b)], &zs_[sz(b)], valid));
    for (int l = 0; l < std::min(16, n_ - b); ++l)  // strict <: the lower index wins a tie
      if (d[l] < best) best = d[l], best_i = b + l;
  }
  return best_i;
}
#else
int BallQuery::members(const float* q, float r2, int k, Index* row) const {
  int found = 0;
  for (int j = 0; j < n_ && found < k; ++j) {
    const float p[3] = {xs_[sz(j)], ys_[sz(j)], zs_[sz(j)]};
    if (squared_distance(q, p) <= r2) row[found++] = j;
  }
  return found;
}

Index BallQuery::nearest(const float* q) const {
  float best = std::numeric_limits<float>::infinity();
  Index best_i = 0;
  for (int j = 0; j < n_; ++j) {
    const float p[3] = {xs_[sz(j)], ys_[sz(j)], zs_[sz(j)]};
    const float d = squared_distance(q, p);
    if (d < best) best = d, best_i = j;
  }
  return best_i;
}
#endif

void BallQuery::search(Index* out_idx, const float* queries, int m, float radius, int k,
                       int num_threads) const {
  if (n_ < 1) throw std::invalid_argument("dslo::kernels::BallQuery::search: empty point set");
  if (m < 0 || k < 1 || !(radius >= 0.f))
    throw std::invalid_argument(
        "dslo::kernels::BallQuery::search: need m >= 0, k >= 1, radius >= 0");
  const float r2 = radius * radius;
  parallel_for(m, num_threads, [&](int i, int /*thread*/) {
    Index* row = out_idx + sz(i) * sz(k);
    const float* q = queries + 3 * sz(i);
    int found = members(q, r2, k, row);
    if (found == 0) {  // empty ball: the nearest point everywhere (decision 4)
      row[0] = nearest(q);
      found = 1;
    }
    for (int j = found; j < k; ++j) row[j] = row[0];
  });
}

void ball_query_reference(Index* out_idx, const float* queries, int m, const float* xyz, int n,
                          float radius, int k) {
  if (n < 1 || m < 0 || k < 1)
    throw std::invalid_argument("dslo::kernels::ball_query_reference: bad sizes");
  for (int i = 0; i < m; ++i) {
    std::vector<Index> members;
    for (int j = 0; j < n; ++j)
      if (squared_distance(&queries[3 * sz(i)], &xyz[3 * sz(j)]) <= radius * radius)
        members.push_back(j);
    if (members.empty()) {
      Index nearest = 0;
      {  // the nearest point, lower index on ties
        float best = std::numeric_limits<float>::infinity();
        for (int j = 0; j < n; ++j) {
          const float d = squared_distance(&queries[3 * sz(i)], &xyz[3 * sz(j)]);
          if (d < best) best = d, nearest = j;
        }
      }
      members.push_back(nearest);
    }
    for (int j = 0; j < k; ++j)
      out_idx[sz(i) * sz(k) + sz(j)] =
          j < static_cast<int>(members.size()) ? members[sz(j)] : members[0];
  }
}

}  // namespace dslo::kernels
