#pragma once
// Pose head (docs/network.md "Pose head"; docs/layer_graph.md head.H.*): from the embedding E and
// the mask logits M of one level, the residual pose (q_d, t_d). Inference only (no dropout).
#include "kernels/dense.hpp"

namespace dslo::layers {

struct PoseHeadWeights {
  kernels::Dense hidden;       ///< Linear 64 -> 256
  kernels::Dense rotation;     ///< Linear 256 -> 4
  kernels::Dense translation;  ///< Linear 256 -> 3
};

/// Largest hidden width pose_head() takes (its buffer lives on the stack).
constexpr int kPoseHeadMaxHidden = 256;

/// w = softmax over the n points of M (per channel), s = sum_i w_i E_i, h = hidden(s),
/// q_d = normalize(rotation(h)) (w, x, y, z), t_d = translation(h) [m].
///   q_d (4), t_d (3) out;  embedding, mask (n, 64).  Serial, allocates nothing.
void pose_head(float* q_d, float* t_d, const float* embedding, const float* mask, int n,
               const PoseHeadWeights& w);

}  // namespace dslo::layers
