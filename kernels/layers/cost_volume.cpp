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

std::size_t cost_volume_point_floats(const CostVolumeWeights& w, int n, int m) {
  // Per point: F_i (n, H), G_j (m, H), e (n, 64), P_f (n, H2), P_e (n, H2).
  return sz(n) * sz(embed_hidden(w) + kWidth + 2 * self_hidden(w)) + sz(m) * sz(embed_hidden(w));
}

std::size_t cost_volume_thread_floats(const CostVolumeWeights& w, int k_query, int k_self) {
  return per_thread_floats(w, k_query, k_self);
}

std::size_t cost_volume_workspace_floats(const CostVolumeWeights& w, int n, int m, int k_query,
                                         int k_self, int num_threads) {
  return cost_volume_point_floats(w, n, m) +
         sz(kernels::resolve_threads(num_threads)) * per_thread_floats(w, k_query, k_self);
}

CostVolumeSteps::CostVolumeSteps(float* out, float* out_e, const PointSet& source,
                                 const PointSet& reference, const Neighbours& query,
                                 const Neighbours& self, const CostVolumeWeights& w, float* points,
                                 float* scratch, std::size_t thread_floats)
    : out_(out),
      out_e_(out_e),
      source_(source),
      reference_(reference),
      query_(query),
      self_(self),
      w_(w),
      scratch_(scratch),
      thread_floats_(thread_floats) {
  const int n = source.n, H = embed_hidden(w), H2 = self_hidden(w);
  f_part_ = points;                            // (n, H)  W_f f_i
  g_part_ = f_part_ + sz(n) * sz(H);           // (m, H)  W_g g_j + b
  e_att_ = g_part_ + sz(reference.n) * sz(H);  // (n, 64) e_i
  pf_part_ = e_att_ + sz(n) * kWidth;          // (n, H2) W_f f_i + b of self_attn.0
  pe_part_ = pf_part_ + sz(n) * sz(H2);        // (n, H2) W_e e_k of self_attn.0
}

void CostVolumeSteps::point_parts(kernels::Team& team) const {
  const int n = source_.n, c = source_.c, H = embed_hidden(w_), H2 = self_hidden(w_);
  // embed.0 columns: G 0..9, f 10..10+C, g 10+C..10+2C.
  const Dense& e0 = w_.embed.layer[0];
  kernels::dense_parallel(f_part_, H, source_.feat, c, n, e0.columns(kGeometryWidth, c),
                          Activation::kNone, false, team);
  Dense g_cols = e0.columns(kGeometryWidth + c, c);
  g_cols.bias = e0.bias;
  kernels::dense_parallel(g_part_, H, reference_.feat, c, reference_.n, g_cols, Activation::kNone,
                          false, team);
  // self_attn.0 columns: geo 0..63, f 64..64+C, e 64+C..128+C.
  const Dense& s0 = w_.self_attn.layer[0];
  Dense f_cols = s0.columns(kWidth, c);
  f_cols.bias = s0.bias;
  kernels::dense_parallel(pf_part_, H2, source_.feat, c, n, f_cols, Activation::kNone, false, team);
}

void CostVolumeSteps::attend(kernels::Team& team, std::atomic<int>& next) const {
  const int n = source_.n, kq = query_.k, H = embed_hidden(w_), A = w_.query_attn.layer[0].out;
  const int per_block = queries_per_block(kq), rows_max = per_block * kq;
  const Dense geo_cols = w_.embed.layer[0].columns(0, kGeometryWidth);
  float* geo = scratch_ + thread_floats_ * sz(team.rank());
  float* h1 = geo + sz(rows_max) * kGeometryWidth;
  float* h2 = h1 + sz(rows_max) * sz(H);
  float* attn_in = h2 + sz(rows_max) * kWidth;
  float* a1 = attn_in + sz(rows_max) * 2 * kWidth;
  float* a = a1 + sz(rows_max) * sz(A);
  team.for_each_claimed(next, block_count(n, per_block), [&](int b) {
    const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * kq;
    kernels::pair_geometry(geo, source_.xyz + 3 * sz(i0), reference_.xyz, query_.row(i0), count,
                           kq);
    // h1 = W_f f_i + (W_g g_j + b) + W_G G_ij, then ReLU.
    add_pair_parts(h1, f_part_ + sz(i0) * sz(H), g_part_, query_.row(i0), count, kq, H);
    kernels::linear(h1, H, geo, kGeometryWidth, rows, geo_cols, true);
    kernels::activate(h1, H, rows, H, Activation::kRelu);
    kernels::dense(h2, kWidth, h1, H, rows, w_.embed.layer[1], Activation::kRelu);
    kernels::dense(attn_in + kWidth, 2 * kWidth, h2, kWidth, rows, w_.embed.layer[2],
                   Activation::kRelu);  // e_ij
    kernels::dense(attn_in, 2 * kWidth, geo, kGeometryWidth, rows, w_.query_geo.layer[0],
                   Activation::kRelu);
    kernels::dense(a1, A, attn_in, 2 * kWidth, rows, w_.query_attn.layer[0], Activation::kRelu);
    kernels::dense(a, kWidth, a1, A, rows, w_.query_attn.layer[1], Activation::kRelu);  // a_ij
    kernels::softmax_weighted_sum(e_att_ + sz(i0) * kWidth, kWidth, a, kWidth, attn_in + kWidth,
                                  2 * kWidth, nullptr, count, kq, kWidth);
  });
}

void CostVolumeSteps::attended_parts(kernels::Team& team) const {
  const int H2 = self_hidden(w_);
  kernels::dense_parallel(pe_part_, H2, e_att_, kWidth, source_.n,
                          w_.self_attn.layer[0].columns(kWidth + source_.c, kWidth),
                          Activation::kNone, false, team);
}

void CostVolumeSteps::aggregate(kernels::Team& team) const {
  const int n = source_.n, ks = self_.k, H2 = self_hidden(w_);
  const int per_block = queries_per_block(ks), rows_max = per_block * ks;
  const Dense geo_cols = w_.self_attn.layer[0].columns(0, kWidth);
  float* geo = scratch_ + thread_floats_ * sz(team.rank());
  float* sg = geo + sz(rows_max) * kGeometryWidth;
  float* h = sg + sz(rows_max) * kWidth;
  float* bw = h + sz(rows_max) * sz(H2);
  team.for_each(block_count(n, per_block), [&](int b) {
    const int i0 = b * per_block, count = std::min(per_block, n - i0), rows = count * ks;
    kernels::pair_geometry(geo, source_.xyz + 3 * sz(i0), source_.xyz, self_.row(i0), count, ks);
    add_pair_parts(h, pf_part_ + sz(i0) * sz(H2), pe_part_, self_.row(i0), count, ks, H2);
    kernels::dense(sg, kWidth, geo, kGeometryWidth, rows, w_.self_geo.layer[0], Activation::kRelu);
    kernels::linear(h, H2, sg, kWidth, rows, geo_cols, true);
    kernels::activate(h, H2, rows, H2, Activation::kRelu);
    kernels::dense(bw, kWidth, h, H2, rows, w_.self_attn.layer[1], Activation::kRelu);  // b_ik
    kernels::softmax_weighted_sum(out_ + sz(i0) * kWidth, kWidth, bw, kWidth, e_att_, kWidth,
                                  self_.row(i0), count, ks, kWidth);
  });
  if (out_e_ != nullptr)
    team.for_share(n, [&](int i0, int i1) {
      std::copy(e_att_ + sz(i0) * kWidth, e_att_ + sz(i1) * kWidth, out_e_ + sz(i0) * kWidth);
    });
}

void cost_volume(float* out, float* out_e, const PointSet& source, const PointSet& reference,
                 const Neighbours& query, const Neighbours& self, const CostVolumeWeights& w,
                 float* workspace, int num_threads) {
  const std::size_t per_thread = per_thread_floats(w, query.k, self.k);
  const CostVolumeSteps steps(out, out_e, source, reference, query, self, w, workspace,
                              workspace + cost_volume_point_floats(w, source.n, reference.n),
                              per_thread);
  // Small volumes stay on the calling thread (as the dense kernels' single-block products).
  const bool parallel = source.n > kernels::kRowBlock || reference.n > kernels::kRowBlock;
  std::atomic<int> next_attend_block{0};
  kernels::parallel_region(parallel ? num_threads : 1, [&](kernels::Team& team) {
    steps.point_parts(team);
    team.barrier();
    steps.attend(team, next_attend_block);
    team.barrier();
    steps.attended_parts(team);
    team.barrier();
    steps.aggregate(team);
  });
}

}  // namespace dslo::layers
