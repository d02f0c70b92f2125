#pragma once
// Attentive cost volume CV(S, R; k_q, k_s) (network.md "Attentive cost volume"; tensor layout in
// docs/layer_graph.md "Tensor naming": CV.embed, CV.query_geo, CV.query_attn, CV.self_geo,
// CV.self_attn). 64 features per source point.
//
// Split first layers (why: the per-point parts cost once per point instead of once per pair):
//   embed.0 [G_ij, f_i, g_j]      = W_G G_ij + (W_f f_i) + (W_g g_j + b), the f/g parts per point;
//   self_attn.0 [geo_ik, f_i, e_k] = W_geo geo_ik + (W_f f_i + b) + (W_e e_k), likewise.
// The geometry G is computed exactly per pair, as in the reference.
#include <cstddef>
#include <cstdint>

#include "kernels/layers/dense.hpp"

namespace dslo::layers {

struct CostVolumeWeights {
  Mlp embed;       ///< [128, 64, 64] over [G_ij (10), f_i (C), g_j (C)]
  Mlp query_geo;   ///< [64] over G_ij
  Mlp query_attn;  ///< [128, 64] over [query_geo (64), e_ij (64)]
  Mlp self_geo;    ///< [64] over G_ik
  Mlp self_attn;   ///< [128, 64] over [self_geo (64), f_i (C), e_k (64)]
  int c = 0;       ///< feature width C of f and g
};

/// Floats of workspace cost_volume() needs for n source and m reference points.
std::size_t cost_volume_workspace_floats(int n, int m, int k_query, int k_self, int num_threads);

///   out         (n, 64)      CV_i
///   out_e       (n, 64)      e_i of step 1 (the attended embedding), kept for inspection; may alias nothing
///   p           (n, 3)       warped source xyz;  f (n, C) source features
///   q           (m, 3)       reference xyz;      g (m, C) reference features
///   nbr_query   (n, k_query) int32 indices into the reference: the k_q nearest to each p_i
///   nbr_self    (n, k_self)  int32 indices into the source: the k_s nearest (found unwarped)
/// Threads: OpenMP over fixed blocks of source points; thread-count independent. Allocates nothing.
void cost_volume(float* out, float* out_e, const float* p, const float* f, int n, const float* q, const float* g, int m,
                 const std::int32_t* nbr_query, int k_query, const std::int32_t* nbr_self, int k_self,
                 const CostVolumeWeights& w, float* workspace, int num_threads);

/// G = [p (3), q (3), q - p (3), |q - p| (1)] for one pair (docs/layer_graph.md G_ij).
void pair_geometry(float* g10, const float* p, const float* q);

}  // namespace dslo::layers
