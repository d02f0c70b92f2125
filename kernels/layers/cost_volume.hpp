#pragma once
// Attentive cost volume CV(S, R; k_q, k_s) (docs/network.md "Attentive cost volume"; tensor
// layout in docs/layer_graph.md "Tensor naming": CV.embed, CV.query_geo, CV.query_attn,
// CV.self_geo, CV.self_attn). kWidth (64) features per source point.
//
// Split first layers (why: the per-point parts cost once per point instead of once per pair):
//   embed.0 [G_ij, f_i, g_j]      = W_G G_ij + (W_f f_i) + (W_g g_j + b), the f/g parts per point;
//   self_attn.0 [geo_ik, f_i, e_k] = W_geo geo_ik + (W_f f_i + b) + (W_e e_k), likewise.
// The geometry G is computed exactly per pair, as in the reference.
#include <atomic>
#include <cstddef>

#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"
#include "kernels/parallel.hpp"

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

/// Floats of workspace cost_volume() needs for n source and m reference points:
/// cost_volume_point_floats(w, n, m) + threads x cost_volume_thread_floats(w, k_query, k_self).
std::size_t cost_volume_workspace_floats(const CostVolumeWeights& w, int n, int m, int k_query,
                                         int k_self, int num_threads);
/// The per-point buffers of one cost volume (alive from its first step to its last).
std::size_t cost_volume_point_floats(const CostVolumeWeights& w, int n, int m);
/// The scratch of one thread (used inside one step only, so other layers' steps on the same
/// thread may share it).
std::size_t cost_volume_thread_floats(const CostVolumeWeights& w, int k_query, int k_self);

/// The cost volume as four steps of a team (kernels/parallel.hpp), for a stage that runs it in
/// its own region beside other layers: each step computes this thread's share and needs every
/// point of the step before it, so the caller puts a team.barrier() between them (and before
/// point_parts where the source features or the reference were written by the team, and before
/// attend where `query` was). Arguments as cost_volume(); `points`: cost_volume_point_floats
/// floats; `scratch` + rank x `thread_floats`: a thread's scratch (>= cost_volume_thread_floats).
class CostVolumeSteps {
 public:
  CostVolumeSteps(float* out, float* out_e, const PointSet& source, const PointSet& reference,
                  const Neighbours& query, const Neighbours& self, const CostVolumeWeights& w,
                  float* points, float* scratch, std::size_t thread_floats);
  /// W_f f_i and W_g g_j + b of embed.0, W_f f_i + b of self_attn.0 (fixed row blocks).
  void point_parts(kernels::Team& team) const;
  /// Step 1 per pair: e_ij, a_ij, e_i = sum_j softmax_j(a_ij) e_ij (fixed query blocks).
  /// The blocks are claimed one at a time from `next` (the team's counter, 0 before the step;
  /// Team::for_each_claimed), not split statically, because queries_per_block(k_q) rarely
  /// divides n: at k_q = 6 a block holds 85 queries, and a static split of 2048 queries (25
  /// blocks) gave one thread 1105 of them and the other 943. A block's result depends on the
  /// block alone.
  void attend(kernels::Team& team, std::atomic<int>& next) const;
  /// W_e e_k of self_attn.0 (fixed row blocks).
  void attended_parts(kernels::Team& team) const;
  /// Step 2 per pair: b_ik, CV_i = sum_k softmax_k(b_ik) e_k (blocks of queries_per_block(k_s)
  /// queries; out_e copied over this thread's share of the points).
  void aggregate(kernels::Team& team) const;

 private:
  float* out_;
  float* out_e_;
  PointSet source_, reference_;
  Neighbours query_, self_;
  const CostVolumeWeights& w_;
  float *f_part_, *g_part_, *e_att_, *pf_part_, *pe_part_;
  float* scratch_;
  std::size_t thread_floats_;
};

///   out        (n, 64)  CV_i
///   out_e      (n, 64)  e_i of step 1 (the attended embedding), for inspection; may be nullptr
///   source     warped source points p (n, 3) and their features f (n, C)
///   reference  reference points q (m, 3) and features g (m, C)
///   query      (n, k_q) indices into the reference: the k_q nearest to each p_i
///   self       (n, k_s) indices into the source: the k_s nearest (found unwarped)
/// Threads: one region (CostVolumeSteps with barriers between) over fixed blocks of source
/// points; thread-count independent. Allocates nothing.
void cost_volume(float* out, float* out_e, const PointSet& source, const PointSet& reference,
                 const Neighbours& query, const Neighbours& self, const CostVolumeWeights& w,
                 float* workspace, int num_threads);

}  // namespace dslo::layers
