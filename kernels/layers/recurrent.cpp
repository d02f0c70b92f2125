#include "kernels/layers/recurrent.hpp"

#include <algorithm>
#include <cmath>

#include "kernels/layers/blocks.hpp"

namespace dslo::layers {
namespace {
constexpr int kW = kStateWidth;
}

std::size_t lstm_workspace_floats(int n, int x_width) {
  // cat (n, 128 + x) = [c' | c, E', x], f (n, 64), i (n, 64), c~ (n, 64), o (n, 64)
  return sz(n) * sz(2 * kW + x_width + 4 * kW);
}

void lstm(float* cell, float* hidden, const float* cell_prev, const float* hidden_prev, const float* x, int x_width,
          int n, const LstmWeights& w, float* workspace, int num_threads) {
  const int cat_w = 2 * kW + x_width;
  float* cat = workspace;
  float* f = cat + sz(n) * sz(cat_w);
  float* ig = f + sz(n) * kW;
  float* cand = ig + sz(n) * kW;
  float* o = cand + sz(n) * kW;
  for (int r = 0; r < n; ++r) {
    float* row = cat + sz(r) * sz(cat_w);
    std::copy(cell_prev + sz(r) * kW, cell_prev + sz(r + 1) * kW, row);
    std::copy(hidden_prev + sz(r) * kW, hidden_prev + sz(r + 1) * kW, row + kW);
    std::copy(x + sz(r) * sz(x_width), x + sz(r + 1) * sz(x_width), row + 2 * kW);
  }
  dense_parallel(f, kW, cat, cat_w, n, w.forget, Activation::kSigmoid, false, num_threads);
  dense_parallel(ig, kW, cat, cat_w, n, w.input, Activation::kSigmoid, false, num_threads);
  dense_parallel(cand, kW, cat + kW, cat_w, n, w.candidate, Activation::kTanh, false, num_threads);  // [E', x]
  for (int r = 0; r < n; ++r)
    for (int ch = 0; ch < kW; ++ch) {
      const std::size_t e = sz(r) * kW + sz(ch);
      cell[e] = f[e] * cell_prev[e] + ig[e] * cand[e];
      cat[sz(r) * sz(cat_w) + sz(ch)] = cell[e];  // the output gate peeks at the new cell
    }
  dense_parallel(o, kW, cat, cat_w, n, w.output, Activation::kSigmoid, false, num_threads);
  for (std::size_t e = 0; e < sz(n) * kW; ++e) hidden[e] = o[e] * std::tanh(cell[e]);
}

std::size_t gru_workspace_floats(int n, int x_width) {
  // cat (n, 64 + x) = [CE | r*CE, x], z (n, 64), r (n, 64), E~ (n, 64)
  return sz(n) * sz(kW + x_width + 3 * kW);
}

void gru(float* out, const float* ce, const float* x, int x_width, int n, const GruWeights& w, float* workspace,
         int num_threads) {
  const int cat_w = kW + x_width;
  float* cat = workspace;
  float* z = cat + sz(n) * sz(cat_w);
  float* r = z + sz(n) * kW;
  float* cand = r + sz(n) * kW;
  for (int i = 0; i < n; ++i) {
    float* row = cat + sz(i) * sz(cat_w);
    std::copy(ce + sz(i) * kW, ce + sz(i + 1) * kW, row);
    std::copy(x + sz(i) * sz(x_width), x + sz(i + 1) * sz(x_width), row + kW);
  }
  dense_parallel(z, kW, cat, cat_w, n, w.update, Activation::kSigmoid, false, num_threads);
  dense_parallel(r, kW, cat, cat_w, n, w.reset, Activation::kSigmoid, false, num_threads);
  for (int i = 0; i < n; ++i)
    for (int ch = 0; ch < kW; ++ch) cat[sz(i) * sz(cat_w) + sz(ch)] = r[sz(i) * kW + sz(ch)] * ce[sz(i) * kW + sz(ch)];
  dense_parallel(cand, kW, cat, cat_w, n, w.candidate, Activation::kTanh, false, num_threads);
  for (std::size_t e = 0; e < sz(n) * kW; ++e) out[e] = (1.f - z[e]) * ce[e] + z[e] * cand[e];
}

std::size_t relay_workspace_floats(int n, int k) {
  // pair_in (n*k, 67), hidden (n*k, 64), pair_out (n*k, 64)
  return sz(n) * sz(k) * (kW + 3 + 2 * kW);
}

void relay_learned(float* out, const float* p, int n, const float* xyz_ref, const float* state_ref,
                   const std::int32_t* nbr, int k, const RelayPathWeights& w, float* workspace) {
  const int in_w = kW + 3, rows = n * k;
  float* pair_in = workspace;
  float* hidden = pair_in + sz(rows) * sz(in_w);
  float* pair_out = hidden + sz(rows) * kW;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k; ++j) {
      const std::int32_t nb = nbr[sz(i) * sz(k) + sz(j)];
      float* row = pair_in + sz(i * k + j) * sz(in_w);
      std::copy(state_ref + sz(nb) * kW, state_ref + sz(nb + 1) * kW, row);
      for (int d = 0; d < 3; ++d) row[kW + d] = xyz_ref[3 * sz(nb) + sz(d)] - p[3 * sz(i) + sz(d)];
    }
  dense(hidden, kW, pair_in, in_w, rows, w.mlp.layer[0], Activation::kRelu);
  dense(pair_out, kW, hidden, kW, rows, w.out, Activation::kNone);
  for (int i = 0; i < n; ++i) {
    float* dst = out + sz(i) * kW;
    const float* src = pair_out + sz(i * k) * kW;
    std::copy(src, src + kW, dst);
    for (int j = 1; j < k; ++j)
      for (int ch = 0; ch < kW; ++ch) dst[ch] = std::max(dst[ch], src[sz(j) * kW + sz(ch)]);
  }
}

void relay_nearest(float* out, int n, const float* state_ref, const std::int32_t* nbr, int k) {
  for (int i = 0; i < n; ++i) {
    const std::int32_t nb = nbr[sz(i) * sz(k)];
    std::copy(state_ref + sz(nb) * kW, state_ref + sz(nb + 1) * kW, out + sz(i) * kW);
  }
}

}  // namespace dslo::layers
