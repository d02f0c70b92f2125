#pragma once
// Reductions over the k pair rows of a query, and over points (docs/network.md: set abstraction
// max, cost volume attention, set upconv max, relay max, pose head). Softmaxes are the stable
// form exp(a - max) / sum exp(a - max) (docs/layer_graph.md "Numeric conventions"). Serial: the
// layers call them inside their own parallel blocks, one output row per call site, so results do
// not depend on the thread count. None of them allocates.
#include "kernels/types.hpp"

namespace dslo::kernels {

/// Most channels the softmax kernels take (their per-channel sums live on the stack).
constexpr int kReduceMaxChannels = 256;

/// out[i, 0:c] = max over j < k of in[i*k + j, 0:c], for i < m. in (m * k, ld_in); k >= 1.
void max_over_neighbours(float* out, int ld_out, const float* in, int ld_in, int m, int k, int c);

/// Attention over neighbours, per channel ch: w_ijch = softmax_j(logits[i*k + j, ch]),
/// out[i, ch] = sum_j w_ijch * v_ij[ch] (j ascending), where the value row v_ij is
/// values[idx[i*k + j]] when idx is given (a per-point value gathered by the neighbour table) and
/// values[i*k + j] (one per pair) when idx is nullptr. logits (m * k, ld_logits), values rows
/// ld_values floats apart, out (m, ld_out). exp is kernels/fast_exp.hpp's (relative error < 3e-7).
/// 1 <= k, 0 <= c <= kReduceMaxChannels (std::invalid_argument otherwise).
void softmax_weighted_sum(float* out, int ld_out, const float* logits, int ld_logits,
                          const float* values, int ld_values, const Index* idx, int m, int k,
                          int c);

/// Pose-head pooling, per channel ch: w_i = softmax over points i of logits[i, ch],
/// out[ch] = sum_i w_i * values[i, ch] (i ascending), exp as above (it was std::exp, scalar:
/// 0.58 ms of serial time at level 0's 2048 x 64, bench/PROFILE.md section 15). logits, values
/// (n, c); out (c).
/// 1 <= n, 0 <= c <= kReduceMaxChannels (std::invalid_argument otherwise).
void softmax_points_weighted_sum(float* out, const float* logits, const float* values, int n,
                                 int c);

/// Plain serial references (double accumulation, std::exp), for the tests. Same layouts, but
/// contiguous: in (m * k, c), logits and per-pair values (m * k, c) or per-point values (n, c).
void max_over_neighbours_reference(float* out, const float* in, int m, int k, int c);
void softmax_weighted_sum_reference(float* out, const float* logits, const float* values,
                                    const Index* idx, int m, int k, int c);
void softmax_points_weighted_sum_reference(float* out, const float* logits, const float* values,
                                           int n, int c);

}  // namespace dslo::kernels
