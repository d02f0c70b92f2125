#include "kernels/layers/set_upconv.hpp"

#include "kernels/gather.hpp"
#include "kernels/parallel.hpp"
#include "kernels/reduce.hpp"

namespace dslo::layers {
namespace {

using kernels::Activation;

int hidden_width(const SetUpconvWeights& w) { return w.pair.layer[0].out; }

// Per thread: dxyz (rows, 3) | h (rows, H) | h2 (rows, 64) | point_in (block, 64 + C)
std::size_t per_thread_floats(const SetUpconvWeights& w, int k) {
  const int per_block = queries_per_block(k);
  return sz(per_block * k) * sz(3 + hidden_width(w) + kWidth) + sz(per_block) * sz(w.point.in());
}

}  // namespace

std::size_t set_upconv_workspace_floats(const SetUpconvWeights& w, int n_coarse, int k,
                                        int num_threads) {
  return sz(n_coarse) * sz(hidden_width(w)) +
         sz(kernels::resolve_threads(num_threads)) * per_thread_floats(w, k);
}

void set_upconv(float* out, const PointSet& fine, const PointSet& coarse, const Neighbours& nbr,
                const SetUpconvWeights& w, float* workspace, int num_threads) {
  const int H = hidden_width(w), k = nbr.k, n = fine.n;
  float* h_part = workspace;  // (m, H) W_h h_k + b
  float* thread_scratch = h_part + sz(coarse.n) * sz(H);
  const std::size_t per_thread = per_thread_floats(w, k);
  const kernels::Dense& p0 = w.pair.layer[0];
  kernels::Dense h_cols = p0.columns(0, kWidth);
  h_cols.bias = p0.bias;
  kernels::dense_parallel(h_part, H, coarse.feat, kWidth, coarse.n, h_cols, Activation::kNone,
                          false, num_threads);
  const kernels::Dense x_cols = p0.columns(kWidth, 3);

  const int per_block = queries_per_block(k), rows_max = per_block * k;
  const int point_width = kWidth + fine.c;
  kernels::parallel_for(block_count(n, per_block), num_threads, [&](int b, int thread) {
    float* dxyz = thread_scratch + per_thread * sz(thread);
    float* h = dxyz + sz(rows_max) * 3;
    float* h2 = h + sz(rows_max) * sz(H);
    float* point_in = h2 + sz(rows_max) * kWidth;
    const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * k;
    // Pair rows: h = (W_h h_k + b) gathered, += W_x (x_k - x_i), ReLU, then the second layer.
    kernels::relative_xyz(dxyz, 3, coarse.xyz, nbr.row(i0), fine.xyz + 3 * sz(i0), count, k);
    kernels::gather_rows(h, H, h_part, H, nbr.row(i0), rows);
    kernels::linear(h, H, dxyz, 3, rows, x_cols, true);
    kernels::activate(h, H, rows, H, Activation::kRelu);
    kernels::dense(h2, kWidth, h, H, rows, w.pair.layer[1], Activation::kRelu);
    // [max_k pair, F_l(i)] then the point MLP.
    kernels::max_over_neighbours(point_in, point_width, h2, kWidth, count, k, kWidth);
    kernels::copy_rows(point_in + kWidth, point_width, fine.feat + sz(i0) * sz(fine.c), fine.c,
                       count, fine.c);
    kernels::dense(out + sz(i0) * kWidth, kWidth, point_in, point_width, count, w.point.layer[0],
                   Activation::kRelu);
  });
}

}  // namespace dslo::layers
