#include "kernels/layers/recurrent.hpp"

#include <cmath>

#include "kernels/fast_exp.hpp"
#include "kernels/gather.hpp"
#include "kernels/parallel.hpp"
#include "kernels/reduce.hpp"

namespace dslo::layers {
namespace {
using kernels::Activation;
}

std::size_t lstm_workspace_floats(int n, int x_width) {
  // cat (n, 128 + x) = [c' | c, E', x], f (n, 64), i (n, 64), c~ (n, 64), o (n, 64)
  return sz(n) * sz(2 * kWidth + x_width + 4 * kWidth);
}

void lstm(float* cell, float* hidden, const float* cell_prev, const float* hidden_prev,
          const float* x, int x_width, int n, const LstmWeights& w, float* workspace,
          int num_threads) {
  const int cat_w = 2 * kWidth + x_width;
  float* cat = workspace;
  float* f = cat + sz(n) * sz(cat_w);
  float* ig = f + sz(n) * kWidth;
  float* cand = ig + sz(n) * kWidth;
  float* o = cand + sz(n) * kWidth;
  kernels::copy_rows(cat, cat_w, cell_prev, kWidth, n, kWidth);
  kernels::copy_rows(cat + kWidth, cat_w, hidden_prev, kWidth, n, kWidth);
  kernels::copy_rows(cat + 2 * kWidth, cat_w, x, x_width, n, x_width);
  kernels::dense_parallel(f, kWidth, cat, cat_w, n, w.forget, Activation::kSigmoid, false,
                          num_threads);
  kernels::dense_parallel(ig, kWidth, cat, cat_w, n, w.input, Activation::kSigmoid, false,
                          num_threads);
  kernels::dense_parallel(cand, kWidth, cat + kWidth, cat_w, n, w.candidate, Activation::kTanh,
                          false,
                          num_threads);  // [E', x]
  for (int r = 0; r < n; ++r)
    for (int ch = 0; ch < kWidth; ++ch) {
      const std::size_t e = sz(r) * kWidth + sz(ch);
      cell[e] = f[e] * cell_prev[e] + ig[e] * cand[e];
      cat[sz(r) * sz(cat_w) + sz(ch)] = cell[e];  // the output gate peeks at the new cell
    }
  kernels::dense_parallel(o, kWidth, cat, cat_w, n, w.output, Activation::kSigmoid, false,
                          num_threads);
  for (std::size_t e = 0; e < sz(n) * kWidth; ++e) hidden[e] = o[e] * kernels::tanh_fast(cell[e]);
}

std::size_t gru_workspace_floats(int n, int x_width) {
  // cat (n, 64 + x) = [CE | r*CE, x], z (n, 64), r (n, 64), E~ (n, 64)
  return sz(n) * sz(kWidth + x_width + 3 * kWidth);
}

void gru_rows(float* out, const float* ce, const float* x, int x_width, int rows,
              const GruWeights& w, float* workspace) {
  const int cat_w = kWidth + x_width;
  float* cat = workspace;
  float* z = cat + sz(rows) * sz(cat_w);
  float* r = z + sz(rows) * kWidth;
  float* cand = r + sz(rows) * kWidth;
  kernels::copy_rows(cat, cat_w, ce, kWidth, rows, kWidth);
  kernels::copy_rows(cat + kWidth, cat_w, x, x_width, rows, x_width);
  kernels::linear(z, kWidth, cat, cat_w, rows, w.update, false);
  kernels::activate(z, kWidth, rows, kWidth, Activation::kSigmoid);
  kernels::linear(r, kWidth, cat, cat_w, rows, w.reset, false);
  kernels::activate(r, kWidth, rows, kWidth, Activation::kSigmoid);
  for (int i = 0; i < rows; ++i)
    for (int ch = 0; ch < kWidth; ++ch)
      cat[sz(i) * sz(cat_w) + sz(ch)] = r[sz(i) * kWidth + sz(ch)] * ce[sz(i) * kWidth + sz(ch)];
  kernels::linear(cand, kWidth, cat, cat_w, rows, w.candidate, false);
  kernels::activate(cand, kWidth, rows, kWidth, Activation::kTanh);
  for (std::size_t e = 0; e < sz(rows) * kWidth; ++e)
    out[e] = (1.f - z[e]) * ce[e] + z[e] * cand[e];
}

void gru(float* out, const float* ce, const float* x, int x_width, int n, const GruWeights& w,
         float* workspace, int num_threads) {
  using kernels::kRowBlock;
  const int blocks = block_count(n, kRowBlock);
  kernels::parallel_region(blocks > 1 ? num_threads : 1, [&](kernels::Team& team) {
    team.for_each(blocks, [&](int b) {
      const int r0 = b * kRowBlock, rows = std::min(kRowBlock, n - r0);
      gru_rows(out + sz(r0) * kWidth, ce + sz(r0) * kWidth, x + sz(r0) * sz(x_width), x_width, rows,
               w, workspace + gru_workspace_floats(r0, x_width));
    });
  });
}

std::size_t relay_workspace_floats(int n, int k) {
  // pair_in (n*k, 67), hidden (n*k, 64), pair_out (n*k, 64)
  return sz(n) * sz(k) * sz(kWidth + 3 + 2 * kWidth);
}

void relay_learned(float* out, const float* p, int n, const PointSet& reference,
                   const Neighbours& nbr, const RelayPathWeights& w, float* workspace) {
  const int in_w = kWidth + 3, k = nbr.k, rows = n * k;
  float* pair_in = workspace;
  float* hidden = pair_in + sz(rows) * sz(in_w);
  float* pair_out = hidden + sz(rows) * kWidth;
  // Pair rows [s_k, x_k - p_i].
  kernels::gather_rows(pair_in, in_w, reference.feat, kWidth, nbr.idx, rows);
  kernels::relative_xyz(pair_in + kWidth, in_w, reference.xyz, nbr.idx, p, n, k);
  kernels::dense(hidden, kWidth, pair_in, in_w, rows, w.mlp.layer[0], Activation::kRelu);
  kernels::dense(pair_out, kWidth, hidden, kWidth, rows, w.out, Activation::kNone);
  kernels::max_over_neighbours(out, kWidth, pair_out, kWidth, n, k, kWidth);
}

void relay_nearest(float* out, int n, const float* state_ref, const Neighbours& nbr) {
  for (int i = 0; i < n; ++i)
    kernels::gather_rows(out + sz(i) * kWidth, kWidth, state_ref, kWidth, nbr.row(i), 1);
}

}  // namespace dslo::layers
