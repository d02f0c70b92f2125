#include "kernels/narrow_mlp.hpp"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define DSLO_NARROW_AVX2 1
#endif

#include <algorithm>
#include <stdexcept>

#include "kernels/types.hpp"

namespace dslo::kernels {
namespace {

// Rows a tile carries through the layers (a group of k rows goes in tiles of at most this).
constexpr int kTileRows = 32;

// W^T of every layer, (in, out) row-major each: the layer's bound weight_t where it has one (the
// network binds them in a libxsmm build), else a copy transposed into `buffer`.
struct Transposed {
  const float* wt[Mlp::kMaxLayers] = {};
};
Transposed transpose_into(float* buffer, const Mlp& m) {
  Transposed t;
  float* p = buffer;
  for (int l = 0; l < m.depth; ++l) {
    const Dense& d = m.layer[l];
    if (d.weight_t != nullptr) {
      t.wt[l] = d.weight_t;
      continue;
    }
    for (int i = 0; i < d.in; ++i)
      for (int o = 0; o < d.out; ++o)
        p[sz(i) * sz(d.out) + sz(o)] = d.weight[sz(o) * sz(d.stride()) + sz(i)];
    t.wt[l] = p;
    p += sz(d.in) * sz(d.out);
  }
  return t;
}

#if defined(DSLO_NARROW_AVX2)
// y (R rows, O) = relu(b + x W^T) for R rows of x (ld_x apart); O / 8 accumulators a row, all in
// registers (R * O / 8 <= 8), the W^T row of an input loaded once for the R rows.
template <int O, int R>
inline void rows_avx2(float* y, const float* x, int ld_x, int in, const float* wt, const float* b) {
  constexpr int V = O / 8;
  __m256 acc[R][V];
  for (int v = 0; v < V; ++v) {
    const __m256 bv = _mm256_loadu_ps(b + 8 * v);
    for (int r = 0; r < R; ++r) acc[r][v] = bv;
  }
  for (int i = 0; i < in; ++i) {
    __m256 w[V];
    for (int v = 0; v < V; ++v) w[v] = _mm256_loadu_ps(wt + sz(i) * O + sz(8 * v));
    for (int r = 0; r < R; ++r) {
      const __m256 xi = _mm256_broadcast_ss(x + sz(r) * sz(ld_x) + sz(i));
      for (int v = 0; v < V; ++v) acc[r][v] = _mm256_fmadd_ps(xi, w[v], acc[r][v]);
    }
  }
  // ReLU as std::max(v, 0): max_ps(0, v) returns v when v is NaN and v's sign for a zero, as
  // std::max does.
  const __m256 zero = _mm256_setzero_ps();
  for (int r = 0; r < R; ++r)
    for (int v = 0; v < V; ++v)
      _mm256_storeu_ps(y + sz(r) * O + sz(8 * v), _mm256_max_ps(zero, acc[r][v]));
}

template <int O>
void layer_tile(float* y, const float* x, int ld_x, int rows, int in, const float* wt,
                const float* b) {
  constexpr int R = O <= 8 ? 8 : O <= 16 ? 4 : O <= 32 ? 2 : 1;
  int r = 0;
  for (; r + R <= rows; r += R)
    rows_avx2<O, R>(y + sz(r) * O, x + sz(r) * sz(ld_x), ld_x, in, wt, b);
  for (; r < rows; ++r) rows_avx2<O, 1>(y + sz(r) * O, x + sz(r) * sz(ld_x), ld_x, in, wt, b);
}

void layer(float* y, const float* x, int ld_x, int rows, int in, int out, const float* wt,
           const float* b) {
  switch (out) {
    case 8:
      return layer_tile<8>(y, x, ld_x, rows, in, wt, b);
    case 16:
      return layer_tile<16>(y, x, ld_x, rows, in, wt, b);
    case 24:
      return layer_tile<24>(y, x, ld_x, rows, in, wt, b);
    case 32:
      return layer_tile<32>(y, x, ld_x, rows, in, wt, b);
    case 40:
      return layer_tile<40>(y, x, ld_x, rows, in, wt, b);
    case 48:
      return layer_tile<48>(y, x, ld_x, rows, in, wt, b);
    case 56:
      return layer_tile<56>(y, x, ld_x, rows, in, wt, b);
    default:
      return layer_tile<64>(y, x, ld_x, rows, in, wt, b);
  }
}
#else
// The same formula in plain loops (a build without AVX2 and FMA).
void layer(float* y, const float* x, int ld_x, int rows, int in, int out, const float* wt,
           const float* b) {
  for (int r = 0; r < rows; ++r) {
    float* yr = y + sz(r) * sz(out);
    for (int o = 0; o < out; ++o) yr[o] = b[o];
    for (int i = 0; i < in; ++i) {
      const float xi = x[sz(r) * sz(ld_x) + sz(i)];
      for (int o = 0; o < out; ++o) yr[o] += xi * wt[sz(i) * sz(out) + sz(o)];
    }
    for (int o = 0; o < out; ++o) yr[o] = std::max(yr[o], 0.f);
  }
}
#endif

}  // namespace

bool narrow_mlp_fits(const Mlp& m) {
  if (m.depth < 1 || m.depth > Mlp::kMaxLayers) return false;
  if (m.in() < 1 || m.in() > kNarrowMaxWidth) return false;
  int weights = 0;
  for (int l = 0; l < m.depth; ++l) {
    const Dense& d = m.layer[l];
    if (d.bias == nullptr || d.out < 8 || d.out > kNarrowMaxWidth || d.out % 8 != 0) return false;
    if (l > 0 && d.in != m.layer[l - 1].out) return false;
    weights += d.in * d.out;
  }
  return weights <= kNarrowMaxWeights;
}

bool narrow_mlp_vectorised() {
#if defined(DSLO_NARROW_AVX2)
  return true;
#else
  return false;
#endif
}

void narrow_mlp_max(float* out, int ld_out, const float* x, int ld_x, int groups, int k,
                    const Mlp& m) {
  if (!narrow_mlp_fits(m))
    throw std::invalid_argument("dslo::kernels::narrow_mlp_max: the MLP is not narrow");
  if (k < 1) throw std::invalid_argument("dslo::kernels::narrow_mlp_max: need k >= 1");
  alignas(32) float weights[kNarrowMaxWeights];
  alignas(32) float ping[kTileRows * kNarrowMaxWidth], pong[kTileRows * kNarrowMaxWidth];
  const Transposed t = transpose_into(weights, m);
  const int width = m.out();
  for (int g = 0; g < groups; ++g) {
    float* dst = out + sz(g) * sz(ld_out);
    for (int j0 = 0; j0 < k; j0 += kTileRows) {
      const int rows = std::min(kTileRows, k - j0);
      const float* in = x + (sz(g) * sz(k) + sz(j0)) * sz(ld_x);
      int ld_in = ld_x;
      float* tile = ping;
      for (int l = 0; l < m.depth; ++l) {
        const Dense& d = m.layer[l];
        tile = l % 2 == 0 ? ping : pong;
        layer(tile, in, ld_in, rows, d.in, d.out, t.wt[l], d.bias);
        in = tile;
        ld_in = d.out;
      }
      // The max over the group's rows, in row order (max_over_neighbours' rule).
      int j = 0;
      if (j0 == 0) {
        std::copy(tile, tile + width, dst);
        j = 1;
      }
      for (; j < rows; ++j) {
        const float* row = tile + sz(j) * sz(width);
        for (int c = 0; c < width; ++c) dst[c] = dst[c] < row[c] ? row[c] : dst[c];
      }
    }
  }
}

}  // namespace dslo::kernels
