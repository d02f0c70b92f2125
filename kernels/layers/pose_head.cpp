#include "kernels/layers/pose_head.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace dslo::layers {

void pose_head(float* q_d, float* t_d, const float* embedding, const float* mask, int n, const PoseHeadWeights& w) {
  constexpr int kW = 64;
  // Softmax over points per channel (stable form), fused with the weighted sum.
  float max_m[kW], sum_e[kW], s[kW];
  std::copy(mask, mask + kW, max_m);
  for (int i = 1; i < n; ++i)
    for (int c = 0; c < kW; ++c) max_m[c] = std::max(max_m[c], mask[static_cast<std::size_t>(i) * kW + c]);
  std::fill(sum_e, sum_e + kW, 0.f);
  std::fill(s, s + kW, 0.f);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < kW; ++c) {
      const std::size_t e = static_cast<std::size_t>(i) * kW + static_cast<std::size_t>(c);
      const float ex = std::exp(mask[e] - max_m[c]);
      sum_e[c] += ex;
      s[c] += ex * embedding[e];
    }
  for (int c = 0; c < kW; ++c) s[c] /= sum_e[c];

  float h[256];
  dense(h, 256, s, kW, 1, w.hidden, Activation::kNone);
  float q[4];
  dense(q, 4, h, 256, 1, w.rotation, Activation::kNone);
  dense(t_d, 3, h, 256, 1, w.translation, Activation::kNone);
  const float norm = std::sqrt((q[0] * q[0] + q[1] * q[1]) + (q[2] * q[2] + q[3] * q[3]));
  for (int i = 0; i < 4; ++i) q_d[i] = q[i] / norm;
}

}  // namespace dslo::layers
