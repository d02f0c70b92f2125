#include "kernels/layers/set_abstraction.hpp"

#include <algorithm>

#include <omp.h>

#include "kernels/layers/blocks.hpp"

namespace dslo::layers {
namespace {

// Per-thread scratch: pair inputs (rows, 3 + c_in), MLP ping-pong, pair outputs (rows, out).
std::size_t per_thread_floats(const Mlp& mlp, int k) {
  const std::size_t rows = sz(queries_per_block(k) * k);
  return rows * sz(mlp.in()) + mlp_scratch_floats(mlp, static_cast<int>(rows)) + rows * sz(mlp.out());
}

}  // namespace

std::size_t set_abstraction_workspace_floats(const Mlp& mlp, int k, int num_threads) {
  return sz(num_threads) * per_thread_floats(mlp, k);
}

void set_abstraction(float* out, const float* xyz_c, int m, const float* xyz, const float* feat, int c_in,
                     const std::int32_t* groups, int k, const Mlp& net, float* workspace, int num_threads) {
  const int per_block = queries_per_block(k);
  const int in_width = 3 + c_in, out_width = net.out();
  const std::size_t per_thread = per_thread_floats(net, k);
  const int blocks = block_count(m, per_block);
#pragma omp parallel for num_threads(num_threads) schedule(static) if (blocks > 1)
  for (int b = 0; b < blocks; ++b) {
    float* pair_in = workspace + per_thread * sz(omp_get_thread_num());
    float* pair_out = pair_in + sz(per_block * k) * sz(in_width);
    float* mlp_scratch = pair_out + sz(per_block * k) * sz(out_width);
    const int c0 = b * per_block, count = std::min(per_block, m - c0);
    // Pair inputs [x_j - x_c, f_j], one row per (centroid, member).
    for (int c = 0; c < count; ++c) {
      const float* centre = xyz_c + 3 * sz(c0 + c);
      for (int j = 0; j < k; ++j) {
        const std::int32_t member = groups[sz(c0 + c) * sz(k) + sz(j)];
        float* row = pair_in + sz(c * k + j) * sz(in_width);
        const float* p = xyz + 3 * sz(member);
        row[0] = p[0] - centre[0];
        row[1] = p[1] - centre[1];
        row[2] = p[2] - centre[2];
        std::copy(feat + sz(member) * sz(c_in), feat + sz(member + 1) * sz(c_in), row + 3);
      }
    }
    mlp(pair_out, out_width, pair_in, in_width, count * k, net, Activation::kRelu, mlp_scratch);
    // Max over each centroid's members.
    for (int c = 0; c < count; ++c) {
      float* dst = out + sz(c0 + c) * sz(out_width);
      const float* src = pair_out + sz(c * k) * sz(out_width);
      std::copy(src, src + out_width, dst);
      for (int j = 1; j < k; ++j)
        for (int ch = 0; ch < out_width; ++ch) dst[ch] = std::max(dst[ch], src[sz(j) * sz(out_width) + sz(ch)]);
    }
  }
}

}  // namespace dslo::layers
