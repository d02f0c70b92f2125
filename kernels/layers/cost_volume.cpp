#include "kernels/layers/cost_volume.hpp"

#include <algorithm>
#include <cmath>

#include <omp.h>

#include "kernels/layers/blocks.hpp"
#include "kernels/layers/fast_exp.hpp"

namespace dslo::layers {
namespace {

constexpr int kEmbedHidden = 128, kWidth = 64, kGeo = 10;

// Per-thread scratch of step 1, in floats, for `rows` pairs:
//   geo (rows, 10) | h1 (rows, 128) | h2 (rows, 64) | attn_in (rows, 128) = [query_geo, e_ij] |
//   a1 (rows, 128) | a (rows, 64)
std::size_t step1_floats(int rows) { return sz(rows) * (10 + 128 + 64 + 128 + 128 + 64); }
// Step 2: geo (rows, 10) | sg (rows, 64) | h (rows, 128) | b (rows, 64)
std::size_t step2_floats(int rows) { return sz(rows) * (10 + 64 + 128 + 64); }

std::size_t per_thread_floats(int k_query, int k_self) {
  return std::max(step1_floats(queries_per_block(k_query) * k_query), step2_floats(queries_per_block(k_self) * k_self));
}

// dst_i = sum_j softmax_j(a_ij) * v_ij, per channel, over the k rows of one query.
//   a (k, lda), v rows at v + j * ldv, dst (64)
void softmax_weighted_sum(float* dst, const float* a, int lda, const float* const* v_rows, int k) {
  float max_a[kWidth], sum_e[kWidth], acc[kWidth];
  std::copy(a, a + kWidth, max_a);
  for (int j = 1; j < k; ++j)
    for (int c = 0; c < kWidth; ++c) max_a[c] = std::max(max_a[c], a[sz(j) * sz(lda) + sz(c)]);
  std::fill(sum_e, sum_e + kWidth, 0.f);
  std::fill(acc, acc + kWidth, 0.f);
  for (int j = 0; j < k; ++j) {
    const float* aj = a + sz(j) * sz(lda);
    const float* vj = v_rows[j];
    for (int c = 0; c < kWidth; ++c) {
      const float e = exp_nonpositive(aj[c] - max_a[c]);
      sum_e[c] += e;
      acc[c] += e * vj[c];
    }
  }
  for (int c = 0; c < kWidth; ++c) dst[c] = acc[c] / sum_e[c];
}

}  // namespace

void pair_geometry(float* g10, const float* p, const float* q) {
  const float dx = q[0] - p[0], dy = q[1] - p[1], dz = q[2] - p[2];
  g10[0] = p[0]; g10[1] = p[1]; g10[2] = p[2];
  g10[3] = q[0]; g10[4] = q[1]; g10[5] = q[2];
  g10[6] = dx;   g10[7] = dy;   g10[8] = dz;
  g10[9] = std::sqrt((dx * dx + dy * dy) + dz * dz);
}

std::size_t cost_volume_workspace_floats(int n, int m, int k_query, int k_self, int num_threads) {
  // Per point: F_i (n, 128), G_j (m, 128), e (n, 64), P_f (n, 128), P_e (n, 128).
  return sz(n) * (128 + 64 + 128 + 128) + sz(m) * 128 + sz(num_threads) * per_thread_floats(k_query, k_self);
}

void cost_volume(float* out, float* out_e, const float* p, const float* f, int n, const float* q, const float* g, int m,
                 const std::int32_t* nbr_query, int k_query, const std::int32_t* nbr_self, int k_self,
                 const CostVolumeWeights& w, float* workspace, int num_threads) {
  const int c = w.c;
  float* f_part = workspace;                       // (n, 128) W_f f_i
  float* g_part = f_part + sz(n) * 128;            // (m, 128) W_g g_j + b
  float* e_att = g_part + sz(m) * 128;             // (n, 64)  e_i
  float* pf_part = e_att + sz(n) * kWidth;         // (n, 128) W_f f_i + b of self_attn.0
  float* pe_part = pf_part + sz(n) * 128;          // (n, 128) W_e e_k of self_attn.0
  float* thread_scratch = pe_part + sz(n) * 128;
  const std::size_t per_thread = per_thread_floats(k_query, k_self);

  // Step 1, per-point parts of embed.0 (columns: G 0..9, f 10..10+C, g 10+C..10+2C).
  const Dense& e0 = w.embed.layer[0];
  dense_parallel(f_part, kEmbedHidden, f, c, n, e0.columns(kGeo, c), Activation::kNone, false, num_threads);
  Dense g_cols = e0.columns(kGeo + c, c);
  g_cols.bias = e0.bias;
  dense_parallel(g_part, kEmbedHidden, g, c, m, g_cols, Activation::kNone, false, num_threads);

  // Step 1, per pair: e_ij, a_ij, then e_i = sum_j softmax_j(a_ij) * e_ij.
  {
    const int per_block = queries_per_block(k_query), blocks = block_count(n, per_block);
    const Dense geo_cols = e0.columns(0, kGeo);
#pragma omp parallel for num_threads(num_threads) schedule(static) if (blocks > 1)
    for (int b = 0; b < blocks; ++b) {
      float* geo = thread_scratch + per_thread * sz(omp_get_thread_num());
      const int rows_max = per_block * k_query;
      float* h1 = geo + sz(rows_max) * kGeo;
      float* h2 = h1 + sz(rows_max) * 128;
      float* attn_in = h2 + sz(rows_max) * 64;
      float* a1 = attn_in + sz(rows_max) * 128;
      float* a = a1 + sz(rows_max) * 128;
      const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * k_query;
      for (int i = 0; i < count; ++i)
        for (int j = 0; j < k_query; ++j) {
          const std::int32_t ref = nbr_query[sz(i0 + i) * sz(k_query) + sz(j)];
          const std::size_t row = sz(i * k_query + j);
          pair_geometry(geo + row * kGeo, p + 3 * sz(i0 + i), q + 3 * sz(ref));
          // h1 = W_f f_i + (W_g g_j + b), then += W_G G_ij below.
          const float* fi = f_part + sz(i0 + i) * 128;
          const float* gj = g_part + sz(ref) * 128;
          float* h = h1 + row * 128;
          for (int ch = 0; ch < 128; ++ch) h[ch] = fi[ch] + gj[ch];
        }
      linear(h1, 128, geo, kGeo, rows, geo_cols, true);
      activate(h1, 128, rows, 128, Activation::kRelu);
      dense(h2, 64, h1, 128, rows, w.embed.layer[1], Activation::kRelu);
      dense(attn_in + 64, 128, h2, 64, rows, w.embed.layer[2], Activation::kRelu);   // e_ij
      dense(attn_in, 128, geo, kGeo, rows, w.query_geo.layer[0], Activation::kRelu);  // query_geo(G_ij)
      dense(a1, 128, attn_in, 128, rows, w.query_attn.layer[0], Activation::kRelu);
      dense(a, 64, a1, 128, rows, w.query_attn.layer[1], Activation::kRelu);          // a_ij
      const float* v_rows[256];
      for (int i = 0; i < count; ++i) {
        for (int j = 0; j < k_query; ++j) v_rows[j] = attn_in + sz(i * k_query + j) * 128 + 64;
        softmax_weighted_sum(e_att + sz(i0 + i) * kWidth, a + sz(i * k_query) * 64, 64, v_rows, k_query);
      }
    }
  }

  // Step 2, per-point parts of self_attn.0 (columns: geo 0..63, f 64..64+C, e 64+C..128+C).
  const Dense& s0 = w.self_attn.layer[0];
  Dense f_cols = s0.columns(kWidth, c);
  f_cols.bias = s0.bias;
  dense_parallel(pf_part, 128, f, c, n, f_cols, Activation::kNone, false, num_threads);
  dense_parallel(pe_part, 128, e_att, kWidth, n, s0.columns(kWidth + c, kWidth), Activation::kNone, false, num_threads);

  // Step 2, per pair: b_ik, then CV_i = sum_k softmax_k(b_ik) * e_k.
  {
    const int per_block = queries_per_block(k_self), blocks = block_count(n, per_block);
    const Dense geo_cols = s0.columns(0, kWidth);
#pragma omp parallel for num_threads(num_threads) schedule(static) if (blocks > 1)
    for (int b = 0; b < blocks; ++b) {
      float* geo = thread_scratch + per_thread * sz(omp_get_thread_num());
      const int rows_max = per_block * k_self;
      float* sg = geo + sz(rows_max) * kGeo;
      float* h = sg + sz(rows_max) * 64;
      float* bw = h + sz(rows_max) * 128;
      const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * k_self;
      for (int i = 0; i < count; ++i)
        for (int k = 0; k < k_self; ++k) {
          const std::int32_t nb = nbr_self[sz(i0 + i) * sz(k_self) + sz(k)];
          const std::size_t row = sz(i * k_self + k);
          pair_geometry(geo + row * kGeo, p + 3 * sz(i0 + i), p + 3 * sz(nb));
          const float* pf = pf_part + sz(i0 + i) * 128;
          const float* pe = pe_part + sz(nb) * 128;
          float* hr = h + row * 128;
          for (int ch = 0; ch < 128; ++ch) hr[ch] = pf[ch] + pe[ch];
        }
      dense(sg, 64, geo, kGeo, rows, w.self_geo.layer[0], Activation::kRelu);
      linear(h, 128, sg, 64, rows, geo_cols, true);
      activate(h, 128, rows, 128, Activation::kRelu);
      dense(bw, 64, h, 128, rows, w.self_attn.layer[1], Activation::kRelu);  // b_ik
      const float* v_rows[256];
      for (int i = 0; i < count; ++i) {
        for (int k = 0; k < k_self; ++k) v_rows[k] = e_att + sz(nbr_self[sz(i0 + i) * sz(k_self) + sz(k)]) * kWidth;
        softmax_weighted_sum(out + sz(i0 + i) * kWidth, bw + sz(i * k_self) * 64, 64, v_rows, k_self);
      }
    }
  }
  if (out_e != nullptr) std::copy(e_att, e_att + sz(n) * kWidth, out_e);
}

}  // namespace dslo::layers
