#pragma once
// What every composite layer shares: the network's one feature width, borrowed views of point
// sets and neighbour tables, and the fixed-size blocking of queries.
//
// Blocking: each block of queries (and their k neighbours) is processed by one thread in its own
// scratch. The block size depends only on k, never on the thread count, so results are
// bit-identical for any num_threads.
#include <algorithm>

#include "kernels/types.hpp"

namespace dslo::layers {

using kernels::Index;
using kernels::sz;

/// Width of every embedding, mask, cost-volume output, recurrent state and relayed state
/// (docs/network.md "Tensor shapes"). The feature widths C_l of the pyramid vary by level.
constexpr int kWidth = 64;
/// Width of the pair geometry G_ij of the cost volume.
constexpr int kGeometryWidth = 10;

/// A borrowed point set: xyz (n, 3) [m] and features (n, c) (feat may be null when c == 0).
struct PointSet {
  const float* xyz = nullptr;
  const float* feat = nullptr;
  int n = 0;
  int c = 0;
};

/// A borrowed neighbour table (m, k): row i holds the k indices (into some point set) of query i.
struct Neighbours {
  const Index* idx = nullptr;
  int k = 0;
  [[nodiscard]] const Index* row(int i) const { return idx + sz(i) * sz(k); }
};

/// Target pair rows per block: big enough for the matrix products, small enough to stay in L2.
constexpr int kPairRowsPerBlock = 512;

/// Queries per block for groups of k neighbours.
constexpr int queries_per_block(int k) { return std::max(1, kPairRowsPerBlock / std::max(1, k)); }

/// Number of blocks covering `count` queries.
constexpr int block_count(int count, int per_block) { return (count + per_block - 1) / per_block; }

}  // namespace dslo::layers
