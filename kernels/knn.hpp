#pragma once
// k-nearest neighbours and ball query over one point set (network.md: pyramid grouping, cost
// volume, set upconv, relay; docs/layer_graph.md decisions 3 and 4).
//
// Tie rule, honoured by every backend: neighbours are ordered by the exact float32 squared
// distance d2 = (dx*dx + dy*dy) + dz*dz (dx = query - point, no FMA), then by lower index.
// When k > n the n sorted neighbours are followed by copies of the first one (d2 likewise).
#include <cstddef>
#include <memory>

#include "kernels/types.hpp"

namespace dslo::kernels {

enum class KnnBackend {
  kAuto,        ///< choose_knn_backend(m, n, k), brute force when no KD tree was built
  kBruteForce,  ///< exact scan of every point, vectorised distances, sorted insertion buffer
  kKdTree,      ///< this library's KD tree (kernels/kdtree.hpp): exact by construction, its
                ///< search allocates nothing; built by set_points(..., build_kd_tree = true)
  kFlann,       ///< FLANN's KDTreeSingleIndex, made exact by a tie-aware result set with a
                ///< pruning margin; built by build_flann_tree(); allocates inside FLANN (a
                ///< small vector per query). A second, independent exact backend.
};

/// The backend KnnBackend::kAuto picks for m queries into n points with k neighbours: the KD
/// tree when the queries' saving over brute force exceeds the tree's build cost, by a cost model
/// fitted to bench/dslo_kernel_bench ("kNN crossover" section); e.g. 2048 queries: the tree for
/// every n of the sweep (128 to 16384); 64 queries: brute force for k = 6, and for k = 32 once
/// n >= 4096.
KnnBackend choose_knn_backend(int m, int n, int k);

/// Largest k the optimised kernels accept (their per-thread buffers live on the stack).
constexpr int kKnnMaxK = 256;

/// A point set prepared for repeated neighbour searches: the engine builds one per point set
/// per frame and searches it several times (FPS centroids, cost volume, upconv, relay).
///
/// Owns copies of the points (both (n,3) and structure-of-arrays), so the caller's buffer may be
/// reused after set_points(). Memory: reserve(max_n) allocates once; set_points() (with or
/// without the KD tree) then allocates nothing for sets of up to max_n points, and searches with
/// kBruteForce, kKdTree or kAuto and ball_query() never allocate. Only the FLANN backend
/// allocates (its build, and inside each of its searches).
///
/// Thread safety: search()/ball_query() are const and safe to call concurrently; set_points(),
/// build_flann_tree() and reserve() must not overlap with anything else on the same object.
/// A moved-from index holds nothing: assign a new one before using it again.
class KnnIndex {
 public:
  KnnIndex();
  ~KnnIndex();
  KnnIndex(KnnIndex&&) noexcept;
  KnnIndex& operator=(KnnIndex&&) noexcept;
  KnnIndex(const KnnIndex&) = delete;
  KnnIndex& operator=(const KnnIndex&) = delete;

  /// Allocates room for sets of up to max_n points so later set_points() calls do not allocate.
  void reserve(int max_n);

  /// Binds the index to xyz (n,3), n >= 1 (copied). With build_kd_tree the library's KD tree is
  /// built now (O(n log n), deterministic); without it, kKdTree searches throw std::logic_error
  /// and kAuto uses brute force. Any FLANN tree of the previous set is dropped.
  /// Tip: pass `choose_knn_backend(m, n, k) == KnnBackend::kKdTree` for the searches planned.
  void set_points(const float* xyz, int n, bool build_kd_tree);

  /// Builds the FLANN tree over the bound points (for KnnBackend::kFlann). Allocates.
  void build_flann_tree();

  int size() const;
  bool has_kd_tree() const;
  bool has_flann_tree() const;
  const float* xyz() const;  ///< the bound points (n,3)

  /// k nearest points of each of m queries.
  ///   out_idx (m, k) int32, nearest first, tie rule above
  ///   out_d2  (m, k) float32 exact squared distances, or nullptr when not wanted
  ///   queries (m, 3)
  /// 1 <= k <= kKnnMaxK; k > size() pads with the first neighbour. Throws std::invalid_argument
  /// on bad sizes, std::logic_error when the requested tree was not built. Complexity: brute
  /// force O(m * n) distance evaluations (vectorised) plus O(m * k log(n / k)) insertions;
  /// KD trees ~O(m * (log n + k)) for spread-out points.
  /// Threads: OpenMP over queries (static schedule); each query's result depends only on the
  /// query, so results are identical for any thread count and for either backend.
  void search(Index* out_idx, float* out_d2, const float* queries, int m, int k, int num_threads,
              KnnBackend backend = KnnBackend::kAuto) const;

  /// Ball query (PointNet++ semantics, docs/layer_graph.md decision 4): for each query the first
  /// k points in index order with d2 <= radius*radius (float32 product); a short group is padded
  /// with its first member; a group with no member at all is filled (all k slots) with the
  /// nearest point (tie rule above).
  ///   out_idx (m, k) int32; queries (m, 3); radius [m] >= 0; 1 <= k.
  /// O(m * n) scan, stops early at k members. Threads: OpenMP over queries, thread-count
  /// independent. Allocates nothing.
  void ball_query(Index* out_idx, const float* queries, int m, float radius, int k,
                  int num_threads) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Plain serial reference of KnnIndex::search: full distance list, std::sort by (d2, index).
/// out_d2 may be nullptr. Any k >= 1. Allocates.
void knn_reference(Index* out_idx, float* out_d2, const float* queries, int m, const float* xyz,
                   int n, int k);

/// Plain serial reference of KnnIndex::ball_query.
void ball_query_reference(Index* out_idx, const float* queries, int m, const float* xyz, int n,
                          float radius, int k);

}  // namespace dslo::kernels
