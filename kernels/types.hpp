#pragma once
// Shared vocabulary of the kernels: index type, sizes, the thread-count rule.
//
// Layout (docs/layer_graph.md, "Layouts"): every array is point-major and row-major.
//   xyz        (n, 3)  float32, x y z of point i at [3i, 3i+1, 3i+2]
//   features   (n, C)  float32, row i = features of point i
//   neighbours (m, k)  int32, row i = the k neighbours of query i, nearest first, ties: lower index
// Kernels take raw pointers with explicit sizes, output first (llama2.c style), and never allocate
// unless their comment says so. Every buffer is caller-owned.
#include <cstddef>
#include <cstdint>

namespace dslo::kernels {

using Index = std::int32_t;  ///< point index inside one point set

/// A non-negative int as a size (negative counts as 0): the one cast for offsets into arrays.
constexpr std::size_t sz(int v) { return static_cast<std::size_t>(v < 0 ? 0 : v); }

/// Thread-count rule shared by every kernel that takes `num_threads`: a value <= 0 means
/// omp_get_max_threads(); otherwise exactly that many threads. Every kernel's result is
/// identical for any thread count (each says how), so `num_threads` only changes speed.
int resolve_threads(int num_threads);

}  // namespace dslo::kernels
