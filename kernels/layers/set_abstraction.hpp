#pragma once
// Set abstraction (network.md "Point feature pyramid", and the coarse estimate's set abstraction
// of "Level 3"): for each centroid c and its group of k points j,
//   out_c = max_j MLP([x_j - x_c (3), f_j (c_in)])
// (pyramid level 0 passes the points themselves as f_j: [x_j - x_c, x_j]).
#include <cstddef>
#include <cstdint>

#include "kernels/layers/dense.hpp"

namespace dslo::layers {

/// Floats of workspace set_abstraction() needs.
std::size_t set_abstraction_workspace_floats(const Mlp& mlp, int k, int num_threads);

///   out       (m, mlp.out())  max-pooled features of each centroid
///   xyz_c     (m, 3)          centroids
///   xyz       (n, 3)          the grouped set
///   feat      (n, c_in)       its features (c_in == mlp.in() - 3)
///   groups    (m, k)          int32 indices into the grouped set
/// Threads: OpenMP over fixed blocks of centroids; thread-count independent. Allocates nothing.
void set_abstraction(float* out, const float* xyz_c, int m, const float* xyz, const float* feat, int c_in,
                     const std::int32_t* groups, int k, const Mlp& mlp, float* workspace, int num_threads);

}  // namespace dslo::layers
