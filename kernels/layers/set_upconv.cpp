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

std::size_t set_upconv_coarse_floats(const SetUpconvWeights& w, int n_coarse) {
  return sz(n_coarse) * sz(hidden_width(w));
}

std::size_t set_upconv_thread_floats(const SetUpconvWeights& w, int k) {
  return per_thread_floats(w, k);
}

std::size_t set_upconv_workspace_floats(const SetUpconvWeights& w, int n_coarse, int k,
                                        int num_threads) {
  return set_upconv_coarse_floats(w, n_coarse) +
         sz(kernels::resolve_threads(num_threads)) * per_thread_floats(w, k);
}

SetUpconvSteps::SetUpconvSteps(float* out, const PointSet& fine, const PointSet& coarse,
                               const Neighbours& nbr, const SetUpconvWeights& w,
                               float* coarse_part, float* scratch, std::size_t thread_floats)
    : out_(out),
      fine_(fine),
      coarse_(coarse),
      nbr_(nbr),
      w_(w),
      h_part_(coarse_part),
      scratch_(scratch),
      thread_floats_(thread_floats) {}

void SetUpconvSteps::coarse_parts(kernels::Team& team) const {
  const kernels::Dense& p0 = w_.pair.layer[0];
  kernels::Dense h_cols = p0.columns(0, kWidth);
  h_cols.bias = p0.bias;
  kernels::dense_parallel(h_part_, hidden_width(w_), coarse_.feat, kWidth, coarse_.n, h_cols,
                          Activation::kNone, false, team);
}

void SetUpconvSteps::pairs(kernels::Team& team) const {
  const int H = hidden_width(w_), k = nbr_.k, n = fine_.n;
  const kernels::Dense x_cols = w_.pair.layer[0].columns(kWidth, 3);
  const int per_block = queries_per_block(k), rows_max = per_block * k;
  const int point_width = kWidth + fine_.c;
  float* dxyz = scratch_ + thread_floats_ * sz(team.rank());
  float* h = dxyz + sz(rows_max) * 3;
  float* h2 = h + sz(rows_max) * sz(H);
  float* point_in = h2 + sz(rows_max) * kWidth;
  team.for_each(block_count(n, per_block), [&](int b) {
    const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * k;
    // Pair rows: h = (W_h h_k + b) gathered, += W_x (x_k - x_i), ReLU, then the second layer.
    kernels::relative_xyz(dxyz, 3, coarse_.xyz, nbr_.row(i0), fine_.xyz + 3 * sz(i0), count, k);
    kernels::gather_rows(h, H, h_part_, H, nbr_.row(i0), rows);
    kernels::linear(h, H, dxyz, 3, rows, x_cols, true);
    kernels::activate(h, H, rows, H, Activation::kRelu);
    kernels::dense(h2, kWidth, h, H, rows, w_.pair.layer[1], Activation::kRelu);
    // [max_k pair, F_l(i)] then the point MLP.
    kernels::max_over_neighbours(point_in, point_width, h2, kWidth, count, k, kWidth);
    kernels::copy_rows(point_in + kWidth, point_width, fine_.feat + sz(i0) * sz(fine_.c), fine_.c,
                       count, fine_.c);
    kernels::dense(out_ + sz(i0) * kWidth, kWidth, point_in, point_width, count,
                   w_.point.layer[0], Activation::kRelu);
  });
}

void set_upconv(float* out, const PointSet& fine, const PointSet& coarse, const Neighbours& nbr,
                const SetUpconvWeights& w, float* workspace, int num_threads) {
  const SetUpconvSteps steps(out, fine, coarse, nbr, w, workspace,
                             workspace + set_upconv_coarse_floats(w, coarse.n),
                             per_thread_floats(w, nbr.k));
  const bool parallel = fine.n > queries_per_block(nbr.k) || coarse.n > kernels::kRowBlock;
  kernels::parallel_region(parallel ? num_threads : 1, [&](kernels::Team& team) {
    steps.coarse_parts(team);
    team.barrier();
    steps.pairs(team);
  });
}

}  // namespace dslo::layers
