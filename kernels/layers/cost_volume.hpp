#pragma once
// Attentive cost volume CV(S, R; k_q, k_s) (docs/network.md "Attentive cost volume"; tensor
// layout in docs/layer_graph.md "Tensor naming": CV.embed, CV.query_geo, CV.query_attn,
// CV.self_geo, CV.self_attn). kWidth (64) features per source point.
//
// Split first layers (why: the per-point parts cost once per point instead of once per pair):
//   embed.0 [G_ij, f_i, g_j]      = W_G G_ij + (W_f f_i) + (W_g g_j + b), the f/g parts per point;
//   self_attn.0 [geo_ik, f_i, e_k] = W_geo geo_ik + (W_f f_i + b) + (W_e e_k), likewise.
// The geometry G is computed exactly per pair, as in the reference.
#include <cstddef>

#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"

namespace dslo::layers {

struct CostVolumeWeights {
  kernels::Mlp embed;       ///< [128, 64, 64] over [G_ij (10), f_i (C), g_j (C)]
  kernels::Mlp query_geo;   ///< [64] over G_ij
  kernels::Mlp query_attn;  ///< [128, 64] over [query_geo (64), e_ij (64)]
  kernels::Mlp self_geo;    ///< [64] over G_ik
  kernels::Mlp self_attn;   ///< [128, 64] over [self_geo (64), f_i (C), e_k (64)]
  /// Feature width C of f and g (the embed MLP's input is 10 + 2C).
  [[nodiscard]] int c() const { return (embed.in() - kGeometryWidth) / 2; }
};

/// Floats of workspace cost_volume() needs for n source and m reference points.
std::size_t cost_volume_workspace_floats(const CostVolumeWeights& w, int n, int m, int k_query,
                                         int k_self, int num_threads);

///   out        (n, 64)  CV_i
///   out_e      (n, 64)  e_i of step 1 (the attended embedding), for inspection; may be nullptr
///   source     warped source points p (n, 3) and their features f (n, C)
///   reference  reference points q (m, 3) and features g (m, C)
///   query      (n, k_q) indices into the reference: the k_q nearest to each p_i
///   self       (n, k_s) indices into the source: the k_s nearest (found unwarped)
/// Threads: OpenMP over fixed blocks of source points; thread-count independent. Allocates nothing.
void cost_volume(float* out, float* out_e, const PointSet& source, const PointSet& reference,
                 const Neighbours& query, const Neighbours& self, const CostVolumeWeights& w,
                 float* workspace, int num_threads);

}  // namespace dslo::layers
