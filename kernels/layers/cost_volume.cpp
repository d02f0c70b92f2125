#include "kernels/layers/cost_volume.hpp"

#include "kernels/gather.hpp"
#include "kernels/parallel.hpp"
#include "kernels/reduce.hpp"

namespace dslo::layers {
namespace {

using kernels::Activation;
using kernels::Dense;

// Widths of the first hidden layers of embed and self_attn (both 128 in the layer graph).
int embed_hidden(const CostVolumeWeights& w) { return w.embed.layer[0].out; }
int self_hidden(const CostVolumeWeights& w) { return w.self_attn.layer[0].out; }

// Per-thread scratch of step 1, in floats, for `rows` pairs:
//   geo (rows, 10) | h1 (rows, H) | h2 (rows, 64) | attn_in (rows, 128) = [query_geo, e_ij] |
//   a1 (rows, A) | a (rows, 64)
std::size_t step1_floats(const CostVolumeWeights& w, int rows) {
  return sz(rows) * sz(kGeometryWidth + embed_hidden(w) + kWidth + 2 * kWidth +
                       w.query_attn.layer[0].out + kWidth);
}
// Step 2: geo (rows, 10) | sg (rows, 64) | h (rows, H2) | b (rows, 64)
std::size_t step2_floats(const CostVolumeWeights& w, int rows) {
  return sz(rows) * sz(kGeometryWidth + kWidth + self_hidden(w) + kWidth);
}

std::size_t per_thread_floats(const CostVolumeWeights& w, int k_query, int k_self) {
  return std::max(step1_floats(w, queries_per_block(k_query) * k_query),
                  step2_floats(w, queries_per_block(k_self) * k_self));
}

// h[i*k + j] = a[i] + b[idx[i*k + j]] for the k pair rows of each of `count` queries: the two
// per-point parts of a split first layer meeting at each pair. a (count, width), h (count*k,
// width).
void add_pair_parts(float* h, const float* a, const float* b, const Index* idx, int count, int k,
                    int width) {
  for (int i = 0; i < count; ++i)
    for (int j = 0; j < k; ++j) {
      const std::size_t row = sz(i) * sz(k) + sz(j);
      const float* ai = a + sz(i) * sz(width);
      const float* bj = b + sz(idx[row]) * sz(width);
      float* hr = h + row * sz(width);
      for (int ch = 0; ch < width; ++ch) hr[ch] = ai[ch] + bj[ch];
    }
}

}  // namespace

std::size_t cost_volume_workspace_floats(const CostVolumeWeights& w, int n, int m, int k_query,
                                         int k_self, int num_threads) {
  // Per point: F_i (n, H), G_j (m, H), e (n, 64), P_f (n, H2), P_e (n, H2).
  return sz(n) * sz(embed_hidden(w) + kWidth + 2 * self_hidden(w)) + sz(m) * sz(embed_hidden(w)) +
         sz(kernels::resolve_threads(num_threads)) * per_thread_floats(w, k_query, k_self);
}

void cost_volume(float* out, float* out_e, const PointSet& source, const PointSet& reference,
                 const Neighbours& query, const Neighbours& self, const CostVolumeWeights& w,
                 float* workspace, int num_threads) {
  const int n = source.n, c = source.c, kq = query.k, ks = self.k;
  const int H = embed_hidden(w), H2 = self_hidden(w), A = w.query_attn.layer[0].out;
  float* f_part = workspace;                        // (n, H)  W_f f_i
  float* g_part = f_part + sz(n) * sz(H);           // (m, H)  W_g g_j + b
  float* e_att = g_part + sz(reference.n) * sz(H);  // (n, 64) e_i
  float* pf_part = e_att + sz(n) * kWidth;          // (n, H2) W_f f_i + b of self_attn.0
  float* pe_part = pf_part + sz(n) * sz(H2);        // (n, H2) W_e e_k of self_attn.0
  float* thread_scratch = pe_part + sz(n) * sz(H2);
  const std::size_t per_thread = per_thread_floats(w, kq, ks);

  // Step 1, per-point parts of embed.0 (columns: G 0..9, f 10..10+C, g 10+C..10+2C).
  const Dense& e0 = w.embed.layer[0];
  kernels::dense_parallel(f_part, H, source.feat, c, n, e0.columns(kGeometryWidth, c),
                          Activation::kNone, false, num_threads);
  Dense g_cols = e0.columns(kGeometryWidth + c, c);
  g_cols.bias = e0.bias;
  kernels::dense_parallel(g_part, H, reference.feat, c, reference.n, g_cols, Activation::kNone,
                          false, num_threads);

  // Step 1, per pair: e_ij, a_ij, then e_i = sum_j softmax_j(a_ij) * e_ij.
  {
    const int per_block = queries_per_block(kq), rows_max = per_block * kq;
    const Dense geo_cols = e0.columns(0, kGeometryWidth);
    kernels::parallel_for(block_count(n, per_block), num_threads, [&](int b, int thread) {
      float* geo = thread_scratch + per_thread * sz(thread);
      float* h1 = geo + sz(rows_max) * kGeometryWidth;
      float* h2 = h1 + sz(rows_max) * sz(H);
      float* attn_in = h2 + sz(rows_max) * kWidth;
      float* a1 = attn_in + sz(rows_max) * 2 * kWidth;
      float* a = a1 + sz(rows_max) * sz(A);
      const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * kq;
      kernels::pair_geometry(geo, source.xyz + 3 * sz(i0), reference.xyz, query.row(i0), count, kq);
      // h1 = W_f f_i + (W_g g_j + b) + W_G G_ij, then ReLU.
      add_pair_parts(h1, f_part + sz(i0) * sz(H), g_part, query.row(i0), count, kq, H);
      kernels::linear(h1, H, geo, kGeometryWidth, rows, geo_cols, true);
      kernels::activate(h1, H, rows, H, Activation::kRelu);
      kernels::dense(h2, kWidth, h1, H, rows, w.embed.layer[1], Activation::kRelu);
      kernels::dense(attn_in + kWidth, 2 * kWidth, h2, kWidth, rows, w.embed.layer[2],
                     Activation::kRelu);  // e_ij
      kernels::dense(attn_in, 2 * kWidth, geo, kGeometryWidth, rows, w.query_geo.layer[0],
                     Activation::kRelu);
      kernels::dense(a1, A, attn_in, 2 * kWidth, rows, w.query_attn.layer[0], Activation::kRelu);
      kernels::dense(a, kWidth, a1, A, rows, w.query_attn.layer[1], Activation::kRelu);  // a_ij
      kernels::softmax_weighted_sum(e_att + sz(i0) * kWidth, kWidth, a, kWidth, attn_in + kWidth,
                                    2 * kWidth, nullptr, count, kq, kWidth);
    });
  }

  // Step 2, per-point parts of self_attn.0 (columns: geo 0..63, f 64..64+C, e 64+C..128+C).
  const Dense& s0 = w.self_attn.layer[0];
  Dense f_cols = s0.columns(kWidth, c);
  f_cols.bias = s0.bias;
  kernels::dense_parallel(pf_part, H2, source.feat, c, n, f_cols, Activation::kNone, false,
                          num_threads);
  kernels::dense_parallel(pe_part, H2, e_att, kWidth, n, s0.columns(kWidth + c, kWidth),
                          Activation::kNone, false, num_threads);

  // Step 2, per pair: b_ik, then CV_i = sum_k softmax_k(b_ik) * e_k.
  {
    const int per_block = queries_per_block(ks), rows_max = per_block * ks;
    const Dense geo_cols = s0.columns(0, kWidth);
    kernels::parallel_for(block_count(n, per_block), num_threads, [&](int b, int thread) {
      float* geo = thread_scratch + per_thread * sz(thread);
      float* sg = geo + sz(rows_max) * kGeometryWidth;
      float* h = sg + sz(rows_max) * kWidth;
      float* bw = h + sz(rows_max) * sz(H2);
      const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * ks;
      kernels::pair_geometry(geo, source.xyz + 3 * sz(i0), source.xyz, self.row(i0), count, ks);
      add_pair_parts(h, pf_part + sz(i0) * sz(H2), pe_part, self.row(i0), count, ks, H2);
      kernels::dense(sg, kWidth, geo, kGeometryWidth, rows, w.self_geo.layer[0], Activation::kRelu);
      kernels::linear(h, H2, sg, kWidth, rows, geo_cols, true);
      kernels::activate(h, H2, rows, H2, Activation::kRelu);
      kernels::dense(bw, kWidth, h, H2, rows, w.self_attn.layer[1], Activation::kRelu);  // b_ik
      kernels::softmax_weighted_sum(out + sz(i0) * kWidth, kWidth, bw, kWidth, e_att, kWidth,
                                    self.row(i0), count, ks, kWidth);
    });
  }
  if (out_e != nullptr) std::copy(e_att, e_att + sz(n) * kWidth, out_e);
}

}  // namespace dslo::layers
