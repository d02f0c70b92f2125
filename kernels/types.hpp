#pragma once
// Shared vocabulary of the kernels: index type, row-major matrix aliases, the thread-count rule.
//
// Layout (docs/layer_graph.md, "Layouts"): every array is point-major and row-major.
//   xyz       (n, 3)  float32, x y z of point i at [3i, 3i+1, 3i+2]
//   features  (n, C)  float32, row i = features of point i
//   neighbours (m, k) int32, row i = the k neighbours of query i, nearest first, ties: lower index
// Kernels take raw pointers with explicit sizes, output first (llama2.c style), and never allocate
// unless their comment says so. Every buffer is caller-owned.
#include <Eigen/Core>
#include <cstdint>

namespace dslo::kernels {

using Index = std::int32_t;  ///< point index inside one point set

using MatrixRM = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MapRM = Eigen::Map<MatrixRM>;
using ConstMapRM = Eigen::Map<const MatrixRM>;

/// Thread-count rule shared by every kernel that takes `num_threads`: a value <= 0 means
/// omp_get_max_threads(); otherwise exactly that many OpenMP threads are requested for the
/// kernel's own parallel region. Every kernel's result is identical for any thread count
/// (each says how), so `num_threads` only changes speed.
int resolve_threads(int num_threads);

}  // namespace dslo::kernels
