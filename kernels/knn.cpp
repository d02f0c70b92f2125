// k-nearest neighbours (brute force, our KD tree, FLANN KD tree) and ball query.
// Compiled with -ffp-contract=off (see CMakeLists.txt): every distance here, FLANN's included,
// is the exact float32 d2 = (dx*dx + dy*dy) + dz*dz.
#include "kernels/knn.hpp"

#include <flann/algorithms/dist.h>
#include <flann/algorithms/kdtree_single_index.h>
#include <flann/util/result_set.h>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/distance.hpp"
#include "kernels/kdtree.hpp"

namespace dslo::kernels {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr int kDistanceBlock = 256;  // distances computed per vectorised pass (stack buffer)

using detail::SortedBuffer;

// Pads rows shorter than k with their first neighbour (k > n).
void pad_row(Index* row_idx, float* row_d2, int have, int k) {
  for (int j = have; j < k; ++j) {
    row_idx[j] = row_idx[0];
    if (row_d2 != nullptr) row_d2[j] = row_d2[0];
  }
}

// FLANN result set that turns its exact tree search into our exact, tie-ruled k-NN.
// FLANN prunes a cell when its (rounded, incrementally updated) lower bound exceeds
// worstDist(), and skips a point when its distance is not below worstDist(). Reporting the
// k-th distance inflated by a relative margin far above that rounding (1e-4 vs ~1e-6 for a
// depth-20 tree) and an absolute one for d2 = 0 means no point whose key could still enter the
// buffer is ever pruned or skipped; the buffer itself then decides by the exact key. Distances
// are recomputed from our own copy with squared_distance(), so FLANN's arithmetic does not
// matter for the result, only for the pruning, which the margin covers.
class ExactKnnResultSet : public flann::ResultSet<float> {
 public:
  ExactKnnResultSet(SortedBuffer* buffer, const float* query, const float* xyz)
      : buffer_(buffer), query_(query), xyz_(xyz) {}

  bool full() const override { return buffer_->count == buffer_->k; }

  float worstDist() const override {
    const float w = buffer_->worst();
    return w == kInf ? kInf : w + w * 1e-4f + 1e-30f;
  }

  void addPoint(float /*flann_dist*/, size_t index) override {
    const Index i = static_cast<Index>(index);
    buffer_->insert(squared_distance(query_, &xyz_[3 * static_cast<std::size_t>(i)]), i);
  }

 private:
  SortedBuffer* buffer_;
  const float* query_;
  const float* xyz_;
};

using FlannTree = flann::KDTreeSingleIndex<flann::L2_3D<float>>;

void check_search_args(int n, int m, int k, const char* what) {
  if (n < 1) throw std::invalid_argument(std::string("dslo::kernels::") + what + ": empty point set");
  if (m < 0) throw std::invalid_argument(std::string("dslo::kernels::") + what + ": m < 0");
  if (k < 1 || k > kKnnMaxK) {
    throw std::invalid_argument(std::string("dslo::kernels::") + what + ": k = " +
                                std::to_string(k) + " outside [1, " +
                                std::to_string(kKnnMaxK) + "]");
  }
}

}  // namespace

struct KnnIndex::Impl {
  int n = 0;
  std::vector<float> xyz;         // (n, 3), FLANN's dataset and the exact recheck
  std::vector<float> xs, ys, zs;  // structure of arrays for the vectorised scan
  detail::KdTree kd;               // backend kKdTree
  std::unique_ptr<FlannTree> flann;  // backend kFlann

  // Brute force: the min(k, n) nearest of q into buf, in tie-rule order. Points are scanned in
  // increasing index, so a candidate equal to the current k-th never displaces it.
#if defined(__AVX512F__)
  // Squared distances of the query to points b..b+15 (lanes outside `valid` are 0), in the
  // engine's one rounding order (dx*dx + dy*dy) + dz*dz: shared by every vector scan.
  __m512 d2_block16(__m512 qx, __m512 qy, __m512 qz, int b, __mmask16 valid) const {
    const __m512 dx = _mm512_sub_ps(qx, _mm512_maskz_loadu_ps(valid, &xs[static_cast<std::size_t>(b)]));
    const __m512 dy = _mm512_sub_ps(qy, _mm512_maskz_loadu_ps(valid, &ys[static_cast<std::size_t>(b)]));
    const __m512 dz = _mm512_sub_ps(qz, _mm512_maskz_loadu_ps(valid, &zs[static_cast<std::size_t>(b)]));
    return _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)), _mm512_mul_ps(dz, dz));
  }

  // Sixteen distances per step (separate multiply/add instructions: the scalar rounding), a
  // compare mask against the current k-th distance, and scalar insertion of the few hits only.
  void brute_one(const float* q, SortedBuffer& buf) const {
    const __m512 qx = _mm512_set1_ps(q[0]), qy = _mm512_set1_ps(q[1]), qz = _mm512_set1_ps(q[2]);
    __m512 worst = _mm512_set1_ps(buf.worst());
    alignas(64) float d[16];
    for (int b = 0; b < n; b += 16) {
      const int len = std::min(16, n - b);
      const __mmask16 valid = static_cast<__mmask16>(len == 16 ? 0xFFFFu : (1u << len) - 1u);
      const __m512 d2 = d2_block16(qx, qy, qz, b, valid);
      unsigned hits = _mm512_mask_cmp_ps_mask(valid, d2, worst, _CMP_LT_OQ);
      if (hits == 0) continue;
      _mm512_store_ps(d, d2);
      while (hits != 0) {  // lanes in increasing index order
        const int l = __builtin_ctz(hits);
        hits &= hits - 1;
        if (d[l] < buf.worst()) buf.insert(d[l], b + l);
      }
      worst = _mm512_set1_ps(buf.worst());
    }
  }
#else
  void brute_one(const float* q, SortedBuffer& buf) const {
    alignas(64) float d[kDistanceBlock];
    const float qx = q[0], qy = q[1], qz = q[2];
    for (int b = 0; b < n; b += kDistanceBlock) {
      const int len = std::min(kDistanceBlock, n - b);
      const float* bx = &xs[static_cast<std::size_t>(b)];
      const float* by = &ys[static_cast<std::size_t>(b)];
      const float* bz = &zs[static_cast<std::size_t>(b)];
      for (int j = 0; j < len; ++j) {
        const float dx = qx - bx[j];
        const float dy = qy - by[j];
        const float dz = qz - bz[j];
        d[j] = (dx * dx + dy * dy) + dz * dz;
      }
      for (int j = 0; j < len; ++j) {
        if (d[j] < buf.worst()) buf.insert(d[j], b + j);
      }
    }
  }
#endif

  // Ball query scan: the first k points in index order with d2 <= r2 into row; returns how many.
#if defined(__AVX512F__)
  int ball_one(const float* q, float r2, int k, Index* row) const {
    const __m512 qx = _mm512_set1_ps(q[0]), qy = _mm512_set1_ps(q[1]), qz = _mm512_set1_ps(q[2]);
    const __m512 vr2 = _mm512_set1_ps(r2);
    int found = 0;
    for (int b = 0; b < n && found < k; b += 16) {
      const int len = std::min(16, n - b);
      const __mmask16 valid = static_cast<__mmask16>(len == 16 ? 0xFFFFu : (1u << len) - 1u);
      const __m512 d2 = d2_block16(qx, qy, qz, b, valid);
      unsigned hits = _mm512_mask_cmp_ps_mask(valid, d2, vr2, _CMP_LE_OQ);
      while (hits != 0 && found < k) {  // members in increasing index order
        row[found++] = b + __builtin_ctz(hits);
        hits &= hits - 1;
      }
    }
    return found;
  }
#else
  int ball_one(const float* q, float r2, int k, Index* row) const {
    int found = 0;
    for (int j = 0; j < n && found < k; ++j) {
      const float dx = q[0] - xs[static_cast<std::size_t>(j)];
      const float dy = q[1] - ys[static_cast<std::size_t>(j)];
      const float dz = q[2] - zs[static_cast<std::size_t>(j)];
      if ((dx * dx + dy * dy) + dz * dz <= r2) row[found++] = j;
    }
    return found;
  }
#endif

  void flann_one(const float* q, SortedBuffer& buf) const {
    ExactKnnResultSet result(&buf, q, xyz.data());
    flann->findNeighbors(result, q, flann::SearchParams(flann::FLANN_CHECKS_UNLIMITED, 0.f, false));
  }
};

KnnBackend choose_knn_backend(int m, int n, int k) {
  // Cost model fitted to bench/dslo_kernel_bench ("kNN crossover", 1 thread, 2-core AVX-512
  // development machine, uniform points in the 60 m crop box). Building our KD tree measured
  // ~0.05 us per point up to 2048 points and ~0.12 us per point above; per query, the
  // brute-force scan costs ~0.35 ns per point plus ~0.03 us per neighbour more than a tree
  // search. The tree pays when the m queries save more than its build (on that sweep this
  // choice is never more than 0.01 ms off the faster backend). Counting a build for every
  // search is conservative: a set searched several times amortises it.
  const double build_us = (n <= 2048 ? 0.05 : 0.12) * n;
  const double saving_us = static_cast<double>(m) * (0.35e-3 * n + 0.03 * k);
  return saving_us > build_us ? KnnBackend::kKdTree : KnnBackend::kBruteForce;
}

KnnIndex::KnnIndex() : impl_(std::make_unique<Impl>()) {}
KnnIndex::~KnnIndex() = default;
KnnIndex::KnnIndex(KnnIndex&&) noexcept = default;
KnnIndex& KnnIndex::operator=(KnnIndex&&) noexcept = default;

void KnnIndex::reserve(int max_n) {
  const auto cap = static_cast<std::size_t>(std::max(0, max_n));
  impl_->xyz.reserve(3 * cap);
  impl_->xs.reserve(cap);
  impl_->ys.reserve(cap);
  impl_->zs.reserve(cap);
  impl_->kd.reserve(max_n);
}

void KnnIndex::set_points(const float* xyz, int n, bool build_kd_tree) {
  if (n < 1) throw std::invalid_argument("dslo::kernels::KnnIndex::set_points: empty point set");
  Impl& s = *impl_;
  s.flann.reset();
  s.kd.clear();
  s.n = n;
  const auto un = static_cast<std::size_t>(n);
  s.xyz.assign(xyz, xyz + 3 * un);
  s.xs.resize(un);
  s.ys.resize(un);
  s.zs.resize(un);
  for (std::size_t i = 0; i < un; ++i) {
    s.xs[i] = xyz[3 * i];
    s.ys[i] = xyz[3 * i + 1];
    s.zs[i] = xyz[3 * i + 2];
  }
  if (build_kd_tree) s.kd.build(s.xyz.data(), n);
}

void KnnIndex::build_flann_tree() {
  Impl& s = *impl_;
  if (s.n < 1) throw std::logic_error("dslo::kernels::KnnIndex::build_flann_tree: no points bound");
  const flann::Matrix<float> data(s.xyz.data(), static_cast<std::size_t>(s.n), 3);
  s.flann = std::make_unique<FlannTree>(data, flann::KDTreeSingleIndexParams(10, true));
  s.flann->buildIndex();
}

int KnnIndex::size() const { return impl_->n; }
bool KnnIndex::has_kd_tree() const { return impl_->kd.built(); }
bool KnnIndex::has_flann_tree() const { return impl_->flann != nullptr; }
const float* KnnIndex::xyz() const { return impl_->xyz.data(); }

void KnnIndex::search(Index* out_idx, float* out_d2, const float* queries, int m, int k,
                      int num_threads, KnnBackend backend) const {
  const Impl& s = *impl_;
  check_search_args(s.n, m, k, "KnnIndex::search");
  if (backend == KnnBackend::kAuto) {
    backend = choose_knn_backend(m, s.n, k);
    if (backend == KnnBackend::kKdTree && !s.kd.built()) backend = KnnBackend::kBruteForce;
  }
  if (backend == KnnBackend::kKdTree && !s.kd.built()) {
    throw std::logic_error("dslo::kernels::KnnIndex::search: KD tree requested but not built");
  }
  if (backend == KnnBackend::kFlann && !s.flann) {
    throw std::logic_error("dslo::kernels::KnnIndex::search: FLANN tree requested but not built");
  }
  const int kk = std::min(k, s.n);
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int i = 0; i < m; ++i) {
    std::uint64_t keys[kKnnMaxK];
    Index* row_idx = out_idx + static_cast<std::size_t>(i) * k;
    SortedBuffer buf{keys, kk};
    const float* q = queries + 3 * static_cast<std::size_t>(i);
    switch (backend) {
      case KnnBackend::kKdTree: s.kd.search(q, buf); break;
      case KnnBackend::kFlann: s.flann_one(q, buf); break;
      default: s.brute_one(q, buf); break;
    }
    float* row_d2 = out_d2 != nullptr ? out_d2 + static_cast<std::size_t>(i) * k : nullptr;
    buf.unpack(row_idx, row_d2);
    pad_row(row_idx, row_d2, kk, k);
  }
}

void KnnIndex::ball_query(Index* out_idx, const float* queries, int m, float radius, int k,
                          int num_threads) const {
  const Impl& s = *impl_;
  if (s.n < 1) throw std::invalid_argument("dslo::kernels::KnnIndex::ball_query: empty point set");
  if (m < 0 || k < 1 || !(radius >= 0.f)) {
    throw std::invalid_argument("dslo::kernels::KnnIndex::ball_query: need m >= 0, k >= 1, radius >= 0");
  }
  const float r2 = radius * radius;
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int i = 0; i < m; ++i) {
    Index* row = out_idx + static_cast<std::size_t>(i) * k;
    const float* q = queries + 3 * static_cast<std::size_t>(i);
    int found = s.ball_one(q, r2, k, row);
    if (found == 0) {  // empty ball: the nearest point everywhere (decision 4)
      std::uint64_t key;
      SortedBuffer buf{&key, 1};
      s.brute_one(q, buf);
      buf.unpack(row, nullptr);
      found = 1;
    }
    pad_row(row, nullptr, found, k);
  }
}

void knn_reference(Index* out_idx, float* out_d2, const float* queries, int m, const float* xyz,
                   int n, int k) {
  if (n < 1 || m < 0 || k < 1) throw std::invalid_argument("dslo::kernels::knn_reference: bad sizes");
  std::vector<std::pair<float, Index>> all(static_cast<std::size_t>(n));
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < n; ++j) all[j] = {squared_distance(&queries[3 * i], &xyz[3 * j]), j};
    std::sort(all.begin(), all.end());  // pair order: d2, then index
    for (int j = 0; j < k; ++j) {
      const auto& pick = all[static_cast<std::size_t>(j < n ? j : 0)];
      out_idx[static_cast<std::size_t>(i) * k + j] = pick.second;
      if (out_d2 != nullptr) out_d2[static_cast<std::size_t>(i) * k + j] = pick.first;
    }
  }
}

void ball_query_reference(Index* out_idx, const float* queries, int m, const float* xyz, int n,
                          float radius, int k) {
  if (n < 1 || m < 0 || k < 1) throw std::invalid_argument("dslo::kernels::ball_query_reference: bad sizes");
  for (int i = 0; i < m; ++i) {
    std::vector<Index> members;
    for (int j = 0; j < n; ++j) {
      if (squared_distance(&queries[3 * i], &xyz[3 * j]) <= radius * radius) members.push_back(j);
    }
    if (members.empty()) {
      Index nearest;
      knn_reference(&nearest, nullptr, &queries[3 * i], 1, xyz, n, 1);
      members.push_back(nearest);
    }
    for (int j = 0; j < k; ++j) {
      out_idx[static_cast<std::size_t>(i) * k + j] =
          j < static_cast<int>(members.size()) ? members[static_cast<std::size_t>(j)] : members[0];
    }
  }
}

}  // namespace dslo::kernels
