#pragma once
// Fixed-size blocking of queries for the grouped layers: each block of queries (and their
// k neighbours) is processed by one thread in its own scratch. The block size depends only on
// k, never on the thread count, so results are bit-identical for any num_threads.
#include <algorithm>
#include <cstddef>

namespace dslo::layers {

/// Target pair rows per block: big enough for the matrix products, small enough to stay in L2.
constexpr int kPairRowsPerBlock = 512;

/// Queries per block for groups of k neighbours.
constexpr int queries_per_block(int k) { return std::max(1, kPairRowsPerBlock / std::max(1, k)); }

/// Number of blocks covering `count` queries.
constexpr int block_count(int count, int per_block) { return (count + per_block - 1) / per_block; }

inline std::size_t sz(int v) { return static_cast<std::size_t>(v < 0 ? 0 : v); }

}  // namespace dslo::layers
