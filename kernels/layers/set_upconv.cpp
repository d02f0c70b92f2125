#include "kernels/layers/set_upconv.hpp"

#include <algorithm>

#include <omp.h>

#include "kernels/layers/blocks.hpp"

namespace dslo::layers {
namespace {

constexpr int kHidden = 128, kWidth = 64;

// Per thread: dxyz (rows, 3) | h (rows, 128) | h2 (rows, 64) | point_in (block, 64 + C)
std::size_t per_thread_floats(int k, int c_fine) {
  const int per_block = queries_per_block(k);
  return sz(per_block * k) * (3 + kHidden + kWidth) + sz(per_block) * sz(kWidth + c_fine);
}

}  // namespace

std::size_t set_upconv_workspace_floats(int n_coarse, int k, int c_fine, int num_threads) {
  return sz(n_coarse) * kHidden + sz(num_threads) * per_thread_floats(k, c_fine);
}

void set_upconv(float* out, const float* xyz_fine, const float* feat_fine, int c_fine, int n, const float* xyz_coarse,
                const float* h_coarse, int m, const std::int32_t* nbr, int k, const SetUpconvWeights& w,
                float* workspace, int num_threads) {
  float* h_part = workspace;  // (m, 128) W_h h_k + b
  float* thread_scratch = h_part + sz(m) * kHidden;
  const std::size_t per_thread = per_thread_floats(k, c_fine);
  const Dense& p0 = w.pair.layer[0];
  Dense h_cols = p0.columns(0, kWidth);
  h_cols.bias = p0.bias;
  dense_parallel(h_part, kHidden, h_coarse, kWidth, m, h_cols, Activation::kNone, false, num_threads);
  const Dense x_cols = p0.columns(kWidth, 3);

  const int per_block = queries_per_block(k);
  const int point_width = kWidth + c_fine;
  const int blocks = block_count(n, per_block);
#pragma omp parallel for num_threads(num_threads) schedule(static) if (blocks > 1)
  for (int b = 0; b < blocks; ++b) {
    float* dxyz = thread_scratch + per_thread * sz(omp_get_thread_num());
    const int rows_max = per_block * k;
    float* h = dxyz + sz(rows_max) * 3;
    float* h2 = h + sz(rows_max) * kHidden;
    float* point_in = h2 + sz(rows_max) * kWidth;
    const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * k;
    for (int i = 0; i < count; ++i) {
      const float* xi = xyz_fine + 3 * sz(i0 + i);
      for (int j = 0; j < k; ++j) {
        const std::int32_t nb = nbr[sz(i0 + i) * sz(k) + sz(j)];
        const std::size_t row = sz(i * k + j);
        const float* xk = xyz_coarse + 3 * sz(nb);
        dxyz[row * 3 + 0] = xk[0] - xi[0];
        dxyz[row * 3 + 1] = xk[1] - xi[1];
        dxyz[row * 3 + 2] = xk[2] - xi[2];
        std::copy(h_part + sz(nb) * kHidden, h_part + sz(nb + 1) * kHidden, h + row * kHidden);
      }
    }
    linear(h, kHidden, dxyz, 3, rows, x_cols, true);
    activate(h, kHidden, rows, kHidden, Activation::kRelu);
    dense(h2, kWidth, h, kHidden, rows, w.pair.layer[1], Activation::kRelu);
    // [max_k pair, F_l(i)] then the point MLP.
    for (int i = 0; i < count; ++i) {
      float* dst = point_in + sz(i) * sz(point_width);
      const float* src = h2 + sz(i * k) * kWidth;
      std::copy(src, src + kWidth, dst);
      for (int j = 1; j < k; ++j)
        for (int ch = 0; ch < kWidth; ++ch) dst[ch] = std::max(dst[ch], src[sz(j) * kWidth + sz(ch)]);
      std::copy(feat_fine + sz(i0 + i) * sz(c_fine), feat_fine + sz(i0 + i + 1) * sz(c_fine), dst + kWidth);
    }
    dense(out + sz(i0) * kWidth, kWidth, point_in, point_width, count, w.point.layer[0], Activation::kRelu);
  }
}

}  // namespace dslo::layers
