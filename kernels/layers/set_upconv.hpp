#pragma once
// Set upconv Up(level l+1 -> l) (network.md "Set upconv"; docs/layer_graph.md up.lL.*):
//   out_i = MLP_point([max_k MLP_pair([h_k (64), x_k - x_i (3)]), F_l(i) (C)])
// with k over the `k` nearest coarse points of fine point i (unwarped, same frame).
// Split first layer of MLP_pair: W_h h_k + b once per coarse point, W_x (x_k - x_i) per pair.
#include <cstddef>
#include <cstdint>

#include "kernels/layers/dense.hpp"

namespace dslo::layers {

struct SetUpconvWeights {
  Mlp pair;   ///< [128, 64] over [h_k (64), x_k - x_i (3)]
  Mlp point;  ///< [64] over [max_k pair (64), F_l(i) (C)]
};

std::size_t set_upconv_workspace_floats(int n_coarse, int k, int c_fine, int num_threads);

///   out        (n, 64)
///   xyz_fine   (n, 3),  feat_fine (n, c_fine)   level l (unwarped)
///   xyz_coarse (m, 3),  h_coarse  (m, 64)       level l+1 (unwarped) and the state upsampled
///   nbr        (n, k)   int32 indices into level l+1
/// Threads: OpenMP over fixed blocks of fine points; thread-count independent. Allocates nothing.
void set_upconv(float* out, const float* xyz_fine, const float* feat_fine, int c_fine, int n, const float* xyz_coarse,
                const float* h_coarse, int m, const std::int32_t* nbr, int k, const SetUpconvWeights& w,
                float* workspace, int num_threads);

}  // namespace dslo::layers
