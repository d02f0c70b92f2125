#pragma once
// Ball query (PointNet++ grouping; docs/network.md "Point feature pyramid", docs/layer_graph.md
// decision 4): for each query the first k points in index order with d2 <= radius^2, a short
// group padded with its first member, an empty ball filled with the nearest point.
//
// The scan is exhaustive by definition ("the first k in index order" needs every earlier point
// checked), so the kernel is a vectorised scan over a structure-of-arrays copy of the set:
// 16 distances per AVX-512 step, in the one rounding order of kernels/distance.hpp.
#include <vector>

#include "kernels/types.hpp"

namespace dslo::kernels {

class BallQuery {
 public:
  /// Allocates for sets of up to max_n points; set_points() then allocates nothing.
  void reserve(int max_n);

  /// Binds to xyz (n, 3), n >= 1 (copied). std::invalid_argument when n < 1.
  void set_points(const float* xyz, int n);

  [[nodiscard]] int size() const { return n_; }

  ///   out_idx (m, k) int32, each row as in the header comment; queries (m, 3);
  ///   radius [m] >= 0; k >= 1 (std::invalid_argument otherwise).
  /// O(m * n), stops early at k members. Threads: OpenMP over queries (parallel_for); identical
  /// for any num_threads. Allocates nothing. Thread-safe: search() is const.
  void search(Index* out_idx, const float* queries, int m, float radius, int k,
              int num_threads) const;

 private:
  int n_ = 0;
  std::vector<float> xs_, ys_, zs_;  // (n) structure of arrays for the vectorised scan

  int members(const float* q, float r2, int k, Index* row) const;  // first k in the ball
  Index nearest(const float* q) const;                             // tie: lower index
};

/// Plain serial reference of BallQuery::search. Allocates.
void ball_query_reference(Index* out_idx, const float* queries, int m, const float* xyz, int n,
                          float radius, int k);

}  // namespace dslo::kernels
