#include "kernels/layers/pose_head.hpp"

#include <cmath>

#include "kernels/layers/layout.hpp"
#include "kernels/reduce.hpp"

namespace dslo::layers {

void pose_head(float* q_d, float* t_d, const float* embedding, const float* mask, int n,
               const PoseHeadWeights& w) {
  using kernels::Activation;
  float s[kWidth];
  kernels::softmax_points_weighted_sum(s, mask, embedding, n, kWidth);
  float h[kPoseHeadMaxHidden];
  const int hidden = w.hidden.out;
  kernels::dense(h, hidden, s, kWidth, 1, w.hidden, Activation::kNone);
  float q[4];
  kernels::dense(q, 4, h, hidden, 1, w.rotation, Activation::kNone);
  kernels::dense(t_d, 3, h, hidden, 1, w.translation, Activation::kNone);
  const float norm = std::sqrt((q[0] * q[0] + q[1] * q[1]) + (q[2] * q[2] + q[3] * q[3]));
  for (int i = 0; i < 4; ++i) q_d[i] = q[i] / norm;
}

}  // namespace dslo::layers
