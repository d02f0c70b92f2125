#pragma once
// Set upconv Up(level l+1 -> l) (docs/network.md "Set upconv"; docs/layer_graph.md up.lL.*):
//   out_i = MLP_point([max_k MLP_pair([h_k (64), x_k - x_i (3)]), F_l(i) (C)])
// with k over the `k` nearest coarse points of fine point i (unwarped, same frame).
// Split first layer of MLP_pair: W_h h_k + b once per coarse point, W_x (x_k - x_i) per pair.
#include <cstddef>

#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"

namespace dslo::layers {

struct SetUpconvWeights {
  kernels::Mlp pair;   ///< [128, 64] over [h_k (64), x_k - x_i (3)]
  kernels::Mlp point;  ///< [64] over [max_k pair (64), F_l(i) (C)]
};

std::size_t set_upconv_workspace_floats(const SetUpconvWeights& w, int n_coarse, int k,
                                        int num_threads);

///   out     (n, 64)
///   fine    level l (unwarped): xyz (n, 3), features F_l (n, C)
///   coarse  level l+1 (unwarped): xyz (m, 3), the state to upsample h (m, 64)
///   nbr     (n, k) indices into level l+1
/// Threads: OpenMP over fixed blocks of fine points; thread-count independent. Allocates nothing.
void set_upconv(float* out, const PointSet& fine, const PointSet& coarse, const Neighbours& nbr,
                const SetUpconvWeights& w, float* workspace, int num_threads);

}  // namespace dslo::layers
