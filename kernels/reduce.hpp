#pragma once
// Reductions over neighbours and over points (network.md: set abstraction max, cost volume
// attention, set upconv max, relay max, pose head). Softmaxes are the stable form
// exp(a - max) / sum exp(a - max) (docs/layer_graph.md "Numeric conventions").
//
// Threads: OpenMP over query rows; each output row is computed by one thread in a fixed order,
// so results are bitwise identical for any thread count. None of them allocates.
#include "kernels/types.hpp"

namespace dslo::kernels {

/// out (m, C) = max over j of in (m, k, C). k >= 1.
void max_over_neighbours(float* out, const float* in, int m, int k, int C, int num_threads);

/// Attention over neighbours, per channel c: w_ijc = softmax_j(logits_ijc),
/// out_ic = sum_j w_ijc * values_ijc (j ascending). logits, values (m, k, C); out (m, C).
void softmax_weighted_sum(float* out, const float* logits, const float* values, int m, int k,
                          int C, int num_threads);

/// As softmax_weighted_sum() with values gathered per neighbour point: values_ijc =
/// values[idx[i, j], c], values (n, C), idx (m, k) (cost volume step 2: e_k).
void softmax_weighted_sum_gathered(float* out, const float* logits, const float* values,
                                   const Index* idx, int m, int k, int C, int num_threads);

/// Pose-head pooling, per channel c: w_ic = softmax over points i of logits_ic,
/// out_c = sum_i w_ic * values_ic (i ascending). logits, values (n, C); out (C). Serial.
void softmax_points_weighted_sum(float* out, const float* logits, const float* values, int n,
                                 int C);

/// Plain serial references (double accumulation), for the tests.
void max_over_neighbours_reference(float* out, const float* in, int m, int k, int C);
void softmax_weighted_sum_reference(float* out, const float* logits, const float* values, int m,
                                    int k, int C);
void softmax_points_weighted_sum_reference(float* out, const float* logits, const float* values,
                                           int n, int C);

}  // namespace dslo::kernels
