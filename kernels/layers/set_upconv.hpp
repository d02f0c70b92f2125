#pragma once
// Set upconv Up(level l+1 -> l) (docs/network.md "Set upconv"; docs/layer_graph.md up.lL.*):
//   out_i = MLP_point([max_k MLP_pair([h_k (64), x_k - x_i (3)]), F_l(i) (C)])
// with k over the `k` nearest coarse points of fine point i (unwarped, same frame).
// Split first layer of MLP_pair: W_h h_k + b once per coarse point, W_x (x_k - x_i) per pair.
#include <cstddef>

#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"
#include "kernels/parallel.hpp"

namespace dslo::layers {

struct SetUpconvWeights {
  kernels::Mlp pair;   ///< [128, 64] over [h_k (64), x_k - x_i (3)]
  kernels::Mlp point;  ///< [64] over [max_k pair (64), F_l(i) (C)]
};

/// set_upconv_coarse_floats(w, n_coarse) + threads x set_upconv_thread_floats(w, k).
std::size_t set_upconv_workspace_floats(const SetUpconvWeights& w, int n_coarse, int k,
                                        int num_threads);
/// The per-coarse-point buffer W_h h_k + b (alive from the first step to the second).
std::size_t set_upconv_coarse_floats(const SetUpconvWeights& w, int n_coarse);
/// The scratch of one thread (used inside one step only).
std::size_t set_upconv_thread_floats(const SetUpconvWeights& w, int k);

///   out     (n, 64)
///   fine    level l (unwarped): xyz (n, 3), features F_l (n, C)
///   coarse  level l+1 (unwarped): xyz (m, 3), the state to upsample h (m, 64)
///   nbr     (n, k) indices into level l+1
/// Threads: one region (SetUpconvSteps, a barrier between) over fixed blocks of fine points;
/// thread-count independent. Allocates nothing.
void set_upconv(float* out, const PointSet& fine, const PointSet& coarse, const Neighbours& nbr,
                const SetUpconvWeights& w, float* workspace, int num_threads);

/// The set upconv as two steps of a team (kernels/parallel.hpp), for a stage region: each step
/// computes this thread's share; pairs() reads every coarse point of coarse_parts(), so a
/// team.barrier() goes between them. `coarse_part`: set_upconv_coarse_floats floats; `scratch`
/// + rank x `thread_floats`: a thread's scratch (>= set_upconv_thread_floats).
class SetUpconvSteps {
 public:
  SetUpconvSteps(float* out, const PointSet& fine, const PointSet& coarse, const Neighbours& nbr,
                 const SetUpconvWeights& w, float* coarse_part, float* scratch,
                 std::size_t thread_floats);
  /// W_h h_k + b over the coarse points (fixed row blocks).
  void coarse_parts(kernels::Team& team) const;
  /// The pair and point MLPs over blocks of queries_per_block(k) fine points.
  void pairs(kernels::Team& team) const;

 private:
  float* out_;
  PointSet fine_, coarse_;
  Neighbours nbr_;
  const SetUpconvWeights& w_;
  float* h_part_;
  float* scratch_;
  std::size_t thread_floats_;
};

}  // namespace dslo::layers
