// Composite layers (kernels/layers) against naive references: each reference builds the
// concatenated inputs of docs/network.md (python/dslo_ref/layers.py) row by row and applies the
// layers with kernels::dense_reference (double accumulation); softmaxes and maxima are plain
// loops in double. The layers instead split first layers into per-point parts, gather, and run
// Eigen in float, so the comparison is within a tolerance:
//   max |got - want| <= kTol * max(1, max |want|),  kTol = 1e-5,
// for weights scaled by 1/sqrt(in) (activations O(1)): float products of up to 330 terms err by
// ~1e-7 relative per layer, through chains of up to 6 layers and two softmaxes; the worst seen
// on an AVX-512 machine was 1e-6 (the pose head's q_d), so kTol leaves a factor of 10.
// Thread counts must not change a single bit (fixed blocks). Workspaces are filled with NaN
// (nothing may read scratch it did not write) and followed by a guard band (nothing may write
// past the size the *_workspace_floats function gave).
// (The grid kNN, exp_nonpositive and dense tests that lived here are in tests/kernels.)
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <utility>
#include <vector>

#include "kernels/dense.hpp"
#include "kernels/knn.hpp"
#include "kernels/layers/cost_volume.hpp"
#include "kernels/layers/pose_head.hpp"
#include "kernels/layers/recurrent.hpp"
#include "kernels/layers/set_abstraction.hpp"
#include "kernels/layers/set_upconv.hpp"

namespace {

namespace k = dslo::kernels;
namespace ly = dslo::layers;
using k::Activation;
using ly::kWidth;

constexpr double kTol = 1e-5;

std::size_t u(int v) { return static_cast<std::size_t>(v); }
double d(float v) { return static_cast<double>(v); }

std::vector<float> random_points(int n, std::mt19937& rng, float extent, float height) {
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  std::vector<float> xyz(3 * u(n));
  for (std::size_t i = 0; i < u(n); ++i) {
    xyz[3 * i] = extent * uni(rng);
    xyz[3 * i + 1] = height * uni(rng);
    xyz[3 * i + 2] = extent * uni(rng);
  }
  return xyz;
}

std::vector<float> random_values(std::size_t count, std::mt19937& rng, float scale = 1.f) {
  std::normal_distribution<float> g(0.f, scale);
  std::vector<float> v(count);
  for (float& x : v) x = g(rng);
  return v;
}

std::vector<k::Index> knn(const std::vector<float>& queries, const std::vector<float>& xyz,
                          int kk) {
  const int m = static_cast<int>(queries.size() / 3), n = static_cast<int>(xyz.size() / 3);
  std::vector<k::Index> idx(u(m) * u(kk));
  k::knn_reference(idx.data(), nullptr, queries.data(), m, xyz.data(), n, kk);
  return idx;
}

// A random dense layer (out, in) with bias, weights ~ N(0, 1/in), owned. Not copyable (the view
// points into the vectors).
// W^T is bound as weight_t, as the network does: a libxsmm build runs libxsmm's product.
struct RandomDense {
  std::vector<float> w, b, wt;
  k::Dense view;
  RandomDense(int out, int in, std::mt19937& rng)
      : w(random_values(u(out) * u(in), rng, 1.f / std::sqrt(static_cast<float>(in)))),
        b(random_values(u(out), rng, 0.1f)),
        wt(u(out) * u(in)) {
    for (std::size_t o = 0; o < u(out); ++o)
      for (std::size_t i = 0; i < u(in); ++i) wt[i * u(out) + o] = w[o * u(in) + i];
    view = {w.data(), b.data(), out, in, in, wt.data()};
  }
  RandomDense(const RandomDense&) = delete;
  RandomDense& operator=(const RandomDense&) = delete;
};

// A random MLP over `in` inputs with the given widths, owned.
struct RandomMlp {
  std::vector<std::unique_ptr<RandomDense>> layers;
  k::Mlp mlp;
  RandomMlp(int in, const std::vector<int>& widths, std::mt19937& rng) {
    for (const int out : widths) {
      layers.push_back(std::make_unique<RandomDense>(out, in, rng));
      in = out;
    }
    mlp.depth = static_cast<int>(layers.size());
    for (std::size_t l = 0; l < layers.size(); ++l) mlp.layer[l] = layers[l]->view;
  }
};

// Naive layer: y (rows, w.out) = act(x (rows, w.in) W^T + b), double accumulation.
std::vector<float> layer_ref(const std::vector<float>& x, int rows, const k::Dense& w,
                             Activation act) {
  std::vector<float> y(u(rows) * u(w.out));
  k::dense_reference(y.data(), x.data(), w.in, rows, w, act);
  return y;
}

// Naive MLP, every layer followed by act.
std::vector<float> mlp_ref(std::vector<float> x, int rows, const k::Mlp& m, Activation act) {
  for (int l = 0; l < m.depth; ++l) x = layer_ref(x, rows, m.layer[l], act);
  return x;
}

// Concatenation builder: rows of [part 0, part 1, ...].
struct Rows {
  std::vector<float> data;
  int width = 0;
  explicit Rows(int w) : width(w) {}
  void add(std::initializer_list<std::pair<const float*, int>> parts) {
    int total = 0;
    for (const auto& part : parts) {
      data.insert(data.end(), part.first, part.first + part.second);
      total += part.second;
    }
    if (total != width) throw std::logic_error("Rows::add: parts do not make a row");
  }
  [[nodiscard]] int rows() const { return static_cast<int>(data.size() / u(width)); }
};

// G = [p (3), q (3), q - p (3), |q - p| (1)].
void geometry(float* g, const float* p, const float* q) {
  double d2 = 0.0;
  for (int c = 0; c < 3; ++c) {
    g[c] = p[c];
    g[3 + c] = q[c];
    g[6 + c] = q[c] - p[c];
    d2 += static_cast<double>(g[6 + c]) * static_cast<double>(g[6 + c]);
  }
  g[9] = static_cast<float>(std::sqrt(d2));
}

// Per channel: out[i, ch] = sum_j softmax_j(logits[i*k + j, ch]) * value(i, j)[ch], in double.
template <typename Value>
std::vector<float> softmax_sum_ref(const std::vector<float>& logits, int m, int kk, int c,
                                   Value value) {
  std::vector<float> out(u(m) * u(c));
  for (int i = 0; i < m; ++i)
    for (int ch = 0; ch < c; ++ch) {
      auto a = [&](int j) {
        return static_cast<double>(logits[(u(i) * u(kk) + u(j)) * u(c) + u(ch)]);
      };
      double mx = a(0);
      for (int j = 1; j < kk; ++j) mx = std::max(mx, a(j));
      double sum = 0.0, acc = 0.0;
      for (int j = 0; j < kk; ++j) {
        const double e = std::exp(a(j) - mx);
        sum += e;
        acc += e * static_cast<double>(value(i, j)[ch]);
      }
      out[u(i) * u(c) + u(ch)] = static_cast<float>(acc / sum);
    }
  return out;
}

// out[i, ch] = max_j in[i*k + j, ch].
std::vector<float> max_ref(const std::vector<float>& in, int m, int kk, int c) {
  std::vector<float> out(u(m) * u(c), -std::numeric_limits<float>::infinity());
  for (std::size_t i = 0; i < u(m); ++i)
    for (std::size_t j = 0; j < u(kk); ++j)
      for (std::size_t ch = 0; ch < u(c); ++ch)
        out[i * u(c) + ch] = std::max(out[i * u(c) + ch], in[(i * u(kk) + j) * u(c) + ch]);
  return out;
}

void check_close(const std::vector<float>& got, const std::vector<float>& want, const char* what) {
  REQUIRE(got.size() == want.size());
  double worst = 0.0, scale = 1.0;
  for (std::size_t i = 0; i < want.size(); ++i) {
    scale = std::max(scale, std::fabs(static_cast<double>(want[i])));
    const double d = std::fabs(static_cast<double>(got[i]) - static_cast<double>(want[i]));
    worst = std::isnan(d) ? std::numeric_limits<double>::infinity() : std::max(worst, d);
  }
  INFO(what << ": max abs error " << worst << ", scale " << scale);
  CHECK(worst <= kTol * scale);
}

// A workspace of `floats` NaNs followed by a guard band.
struct Workspace {
  static constexpr std::size_t kGuard = 4096;
  static constexpr float kSentinel = 7.25e30f;
  std::vector<float> buf;
  std::size_t size;
  explicit Workspace(std::size_t floats)
      : buf(floats + kGuard, std::numeric_limits<float>::quiet_NaN()), size(floats) {
    std::fill(buf.begin() + static_cast<std::ptrdiff_t>(size), buf.end(), kSentinel);
  }
  float* data() { return buf.data(); }
  [[nodiscard]] bool guard_intact() const {
    return std::all_of(buf.begin() + static_cast<std::ptrdiff_t>(size), buf.end(),
                       [](float v) { return v == kSentinel; });
  }
};

}  // namespace

// ---------------------------------------------------------------------------------------------

namespace {

// Naive set abstraction: out_c = max_j MLP([x_j - x_c, f_j]).
std::vector<float> set_abstraction_ref(const std::vector<float>& centroids,
                                       const ly::PointSet& grouped,
                                       const std::vector<k::Index>& groups, int kk,
                                       const k::Mlp& mlp) {
  const int m = static_cast<int>(centroids.size() / 3);
  Rows pairs(3 + grouped.c);
  for (std::size_t i = 0; i < u(m); ++i)
    for (std::size_t j = 0; j < u(kk); ++j) {
      const auto nb = u(groups[i * u(kk) + j]);
      float rel[3];
      for (std::size_t c = 0; c < 3; ++c) rel[c] = grouped.xyz[3 * nb + c] - centroids[3 * i + c];
      pairs.add({{rel, 3}, {grouped.feat + nb * u(grouped.c), grouped.c}});
    }
  return max_ref(mlp_ref(pairs.data, pairs.rows(), mlp, Activation::kRelu), m, kk, mlp.out());
}

}  // namespace

TEST_CASE("set_abstraction equals the naive grouped MLP and max", "[layers][set_abstraction]") {
  std::mt19937 rng(1);
  struct Shape {
    int n, m, k, c;
    std::vector<int> widths;
  };
  // Level 0 ([x_j - x_c, x_j], [8, 8, 16]), level 2 (C = 32, [32, 32, 64]), the coarse set
  // abstraction (C = 64, [128, 64, 64]); m not a multiple of the block (512 / k centroids).
  const Shape shapes[] = {{1000, 250, 32, 3, {8, 8, 16}},
                          {300, 100, 16, 32, {32, 32, 64}},
                          {128, 33, 8, 64, {128, 64, 64}}};
  for (const Shape& s : shapes) {
    const auto xyz = random_points(s.n, rng, 30.f, 2.f);
    const auto feat = s.c == 3 ? xyz : random_values(u(s.n) * u(s.c), rng);
    const std::vector<float> centroids(xyz.begin(), xyz.begin() + 3 * s.m);
    const auto groups = knn(centroids, xyz, s.k);
    const RandomMlp net(3 + s.c, s.widths, rng);
    const ly::PointSet grouped{xyz.data(), feat.data(), s.n, s.c};
    const auto want = set_abstraction_ref(centroids, grouped, groups, s.k, net.mlp);
    std::vector<float> first;
    for (const int threads : {1, 2}) {
      Workspace ws(ly::set_abstraction_workspace_floats(net.mlp, s.k, threads));
      std::vector<float> got(u(s.m) * u(net.mlp.out()), -1.f);
      ly::set_abstraction(got.data(), centroids.data(), s.m, grouped, {groups.data(), s.k}, net.mlp,
                          ws.data(), threads);
      INFO("n " << s.n << ", m " << s.m << ", k " << s.k << ", C " << s.c << ", threads "
                << threads);
      CHECK(ws.guard_intact());
      if (threads == 1) {
        check_close(got, want, "set_abstraction");
        first = got;
      } else {
        CHECK(got == first);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------

namespace {

struct CostVolumeNet {
  RandomMlp embed, query_geo, query_attn, self_geo, self_attn;
  ly::CostVolumeWeights w;
  CostVolumeNet(int c, std::mt19937& rng)
      : embed(10 + 2 * c, {128, kWidth, kWidth}, rng),
        query_geo(10, {kWidth}, rng),
        query_attn(2 * kWidth, {128, kWidth}, rng),
        self_geo(10, {kWidth}, rng),
        self_attn(2 * kWidth + c, {128, kWidth}, rng) {
    w.embed = embed.mlp;
    w.query_geo = query_geo.mlp;
    w.query_attn = query_attn.mlp;
    w.self_geo = self_geo.mlp;
    w.self_attn = self_attn.mlp;
  }
};

// Naive cost volume (python/dslo_ref/layers.py CostVolume.forward), returning CV and e.
std::pair<std::vector<float>, std::vector<float>> cost_volume_ref(
    const ly::PointSet& S, const ly::PointSet& R, const std::vector<k::Index>& query, int kq,
    const std::vector<k::Index>& self, int ks, const ly::CostVolumeWeights& w) {
  const int n = S.n, c = S.c;
  // Step 1: e_ij = embed([G_ij, f_i, g_j]), a_ij = query_attn([query_geo(G_ij), e_ij]).
  Rows geo(10), embed_in(10 + 2 * c);
  for (std::size_t i = 0; i < u(n); ++i)
    for (std::size_t j = 0; j < u(kq); ++j) {
      const auto nb = u(query[i * u(kq) + j]);
      float g[10];
      geometry(g, S.xyz + 3 * i, R.xyz + 3 * nb);
      geo.add({{g, 10}});
      embed_in.add({{g, 10}, {S.feat + i * u(c), c}, {R.feat + nb * u(c), c}});
    }
  const auto e_ij = mlp_ref(embed_in.data, embed_in.rows(), w.embed, Activation::kRelu);
  const auto qg = mlp_ref(geo.data, geo.rows(), w.query_geo, Activation::kRelu);
  Rows attn_in(2 * kWidth);
  for (std::size_t r = 0; r < u(n * kq); ++r)
    attn_in.add({{&qg[r * kWidth], kWidth}, {&e_ij[r * kWidth], kWidth}});
  const auto a = mlp_ref(attn_in.data, attn_in.rows(), w.query_attn, Activation::kRelu);
  const auto e = softmax_sum_ref(
      a, n, kq, kWidth, [&](int i, int j) { return &e_ij[(u(i) * u(kq) + u(j)) * kWidth]; });
  // Step 2: b_ik = self_attn([self_geo(G_ik), f_i, e_k]) with G_ik over the (warped) source.
  Rows self_geo_in(10);
  for (std::size_t i = 0; i < u(n); ++i)
    for (std::size_t j = 0; j < u(ks); ++j) {
      float g[10];
      geometry(g, S.xyz + 3 * i, S.xyz + 3 * u(self[i * u(ks) + j]));
      self_geo_in.add({{g, 10}});
    }
  const auto sg = mlp_ref(self_geo_in.data, self_geo_in.rows(), w.self_geo, Activation::kRelu);
  Rows self_in(2 * kWidth + c);
  for (std::size_t i = 0; i < u(n); ++i)
    for (std::size_t j = 0; j < u(ks); ++j) {
      const std::size_t r = i * u(ks) + j;
      self_in.add(
          {{&sg[r * kWidth], kWidth}, {S.feat + i * u(c), c}, {&e[u(self[r]) * kWidth], kWidth}});
    }
  const auto b = mlp_ref(self_in.data, self_in.rows(), w.self_attn, Activation::kRelu);
  auto cv = softmax_sum_ref(
      b, n, ks, kWidth, [&](int i, int j) { return &e[u(self[u(i) * u(ks) + u(j)]) * kWidth]; });
  return {cv, e};
}

}  // namespace

TEST_CASE("cost_volume with its split first layers equals the naive concatenated form",
          "[layers][cost_volume]") {
  std::mt19937 rng(7);
  struct Shape {
    int n, m, kq, ks, c;
  };
  // Refinement at level 0 (C = 16, k_q = 6, k_s = 4), the coarse volume (C = 64, k_q = 32),
  // level 3 (C = 128: the embed weight 128 x 266 exceeds kMaxProductFloats and only works split).
  const Shape shapes[] = {{300, 250, 6, 4, 16}, {100, 120, 32, 4, 64}, {64, 64, 6, 4, 128}};
  for (const Shape& s : shapes) {
    const auto p = random_points(s.n, rng, 20.f, 2.f), q = random_points(s.m, rng, 20.f, 2.f);
    const auto f = random_values(u(s.n) * u(s.c), rng), g = random_values(u(s.m) * u(s.c), rng);
    const auto unwarped =
        random_points(s.n, rng, 20.f, 2.f);  // self neighbours come from another set
    const auto query = knn(p, q, s.kq), self = knn(unwarped, unwarped, s.ks);
    const CostVolumeNet net(s.c, rng);
    const ly::PointSet source{p.data(), f.data(), s.n, s.c},
        reference{q.data(), g.data(), s.m, s.c};
    const auto [want_cv, want_e] =
        cost_volume_ref(source, reference, query, s.kq, self, s.ks, net.w);
    std::vector<float> first;
    for (const int threads : {1, 2}) {
      Workspace ws(ly::cost_volume_workspace_floats(net.w, s.n, s.m, s.kq, s.ks, threads));
      std::vector<float> cv(u(s.n) * kWidth, -1.f), e(cv.size(), -1.f), cv_only(cv.size(), -1.f);
      ly::cost_volume(cv.data(), e.data(), source, reference, {query.data(), s.kq},
                      {self.data(), s.ks}, net.w, ws.data(), threads);
      INFO("n " << s.n << ", m " << s.m << ", k_q " << s.kq << ", k_s " << s.ks << ", C " << s.c
                << ", threads " << threads);
      CHECK(ws.guard_intact());
      ly::cost_volume(cv_only.data(), nullptr, source, reference, {query.data(), s.kq},
                      {self.data(), s.ks}, net.w, ws.data(), threads);
      CHECK(cv_only == cv);
      if (threads == 1) {
        check_close(e, want_e, "cost volume e_i");
        check_close(cv, want_cv, "cost volume CV_i");
        first = cv;
      } else {
        CHECK(cv == first);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------

namespace {

struct UpconvNet {
  RandomMlp pair, point;
  ly::SetUpconvWeights w;
  UpconvNet(int c, std::mt19937& rng)
      : pair(kWidth + 3, {128, kWidth}, rng), point(kWidth + c, {kWidth}, rng) {
    w.pair = pair.mlp;
    w.point = point.mlp;
  }
};

// Naive set upconv: out_i = MLP_point([max_k MLP_pair([h_k, x_k - x_i]), F_l(i)]).
std::vector<float> set_upconv_ref(const ly::PointSet& fine, const ly::PointSet& coarse,
                                  const std::vector<k::Index>& nbr, int kk,
                                  const ly::SetUpconvWeights& w) {
  Rows pairs(kWidth + 3);
  for (std::size_t i = 0; i < u(fine.n); ++i)
    for (std::size_t j = 0; j < u(kk); ++j) {
      const auto nb = u(nbr[i * u(kk) + j]);
      float rel[3];
      for (std::size_t c = 0; c < 3; ++c) rel[c] = coarse.xyz[3 * nb + c] - fine.xyz[3 * i + c];
      pairs.add({{coarse.feat + nb * kWidth, kWidth}, {rel, 3}});
    }
  const auto pooled =
      max_ref(mlp_ref(pairs.data, pairs.rows(), w.pair, Activation::kRelu), fine.n, kk, kWidth);
  Rows point_in(kWidth + fine.c);
  for (std::size_t i = 0; i < u(fine.n); ++i)
    point_in.add({{&pooled[i * kWidth], kWidth}, {fine.feat + i * u(fine.c), fine.c}});
  return mlp_ref(point_in.data, point_in.rows(), w.point, Activation::kRelu);
}

}  // namespace

TEST_CASE("set_upconv with its split first layer equals the naive concatenated form",
          "[layers][set_upconv]") {
  std::mt19937 rng(11);
  struct Shape {
    int n, m, k, c;
  };
  // Level 0 from level 1 (C = 16, k = 8; 64 fine points per block), level 2 from 3 (C = 64).
  const Shape shapes[] = {{200, 50, 8, 16}, {130, 64, 8, 64}, {70, 20, 1, 32}};
  for (const Shape& s : shapes) {
    const UpconvNet net(s.c, rng);
    const auto fine_xyz = random_points(s.n, rng, 10.f, 1.f),
               coarse_xyz = random_points(s.m, rng, 10.f, 1.f);
    const auto feat = random_values(u(s.n) * u(s.c), rng), h = random_values(u(s.m) * kWidth, rng);
    const auto nbr = knn(fine_xyz, coarse_xyz, s.k);
    const ly::PointSet fine{fine_xyz.data(), feat.data(), s.n, s.c},
        coarse{coarse_xyz.data(), h.data(), s.m, kWidth};
    const auto want = set_upconv_ref(fine, coarse, nbr, s.k, net.w);
    std::vector<float> first;
    for (const int threads : {1, 2}) {
      Workspace ws(ly::set_upconv_workspace_floats(net.w, s.m, s.k, threads));
      std::vector<float> got(u(s.n) * kWidth, -1.f);
      ly::set_upconv(got.data(), fine, coarse, {nbr.data(), s.k}, net.w, ws.data(), threads);
      INFO("n " << s.n << ", m " << s.m << ", k " << s.k << ", C " << s.c << ", threads "
                << threads);
      CHECK(ws.guard_intact());
      if (threads == 1) {
        check_close(got, want, "set_upconv");
        first = got;
      } else {
        CHECK(got == first);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------

namespace {

std::vector<float> concat_rows(int n, std::initializer_list<std::pair<const float*, int>> parts) {
  int width = 0;
  for (const auto& part : parts) width += part.second;
  Rows rows(width);
  std::vector<float> row;
  for (std::size_t i = 0; i < u(n); ++i) {
    row.clear();
    for (const auto& part : parts)
      row.insert(row.end(), part.first + i * u(part.second), part.first + (i + 1) * u(part.second));
    rows.add({{row.data(), width}});
  }
  return rows.data;
}

}  // namespace

TEST_CASE("lstm equals the naive peephole LSTM on concatenated inputs", "[layers][lstm]") {
  std::mt19937 rng(13);
  const int n = 64, xw = kWidth + 128;  // level 3: x = [RE3 (64), F_3 (128)]
  const RandomDense forget(kWidth, 2 * kWidth + xw, rng), input(kWidth, 2 * kWidth + xw, rng),
      candidate(kWidth, kWidth + xw, rng), output(kWidth, 2 * kWidth + xw, rng);
  const ly::LstmWeights w{forget.view, input.view, candidate.view, output.view};
  const auto c_prev = random_values(u(n) * kWidth, rng), e_prev = random_values(u(n) * kWidth, rng);
  const auto x = random_values(u(n) * u(xw), rng);

  const auto cex =
      concat_rows(n, {{c_prev.data(), kWidth}, {e_prev.data(), kWidth}, {x.data(), xw}});
  const auto ex = concat_rows(n, {{e_prev.data(), kWidth}, {x.data(), xw}});
  const auto f = layer_ref(cex, n, forget.view, Activation::kSigmoid);
  const auto i = layer_ref(cex, n, input.view, Activation::kSigmoid);
  const auto ct = layer_ref(ex, n, candidate.view, Activation::kTanh);
  std::vector<float> c(u(n) * kWidth), hidden(c.size());
  for (std::size_t e = 0; e < c.size(); ++e)
    c[e] = static_cast<float>(d(f[e]) * d(c_prev[e]) + d(i[e]) * d(ct[e]));
  const auto o =
      layer_ref(concat_rows(n, {{c.data(), kWidth}, {e_prev.data(), kWidth}, {x.data(), xw}}), n,
                output.view, Activation::kSigmoid);
  for (std::size_t e = 0; e < c.size(); ++e)
    hidden[e] = static_cast<float>(d(o[e]) * std::tanh(d(c[e])));

  std::vector<float> first_c, first_h;
  for (const int threads : {1, 2}) {
    Workspace ws(ly::lstm_workspace_floats(n, xw));
    std::vector<float> cell(c.size(), -1.f), hid(c.size(), -1.f);
    ly::lstm(cell.data(), hid.data(), c_prev.data(), e_prev.data(), x.data(), xw, n, w, ws.data(),
             threads);
    INFO("threads " << threads);
    CHECK(ws.guard_intact());
    if (threads == 1) {
      check_close(cell, c, "lstm cell");
      check_close(hid, hidden, "lstm hidden");
      first_c = cell;
      first_h = hid;
    } else {
      CHECK(cell == first_c);
      CHECK(hid == first_h);
    }
  }
}

TEST_CASE("gru equals the naive gated unit on concatenated inputs", "[layers][gru]") {
  std::mt19937 rng(17);
  const int n = 300, c = 32, xw = kWidth + c;  // level 1: x = [RE_1 (64), F_1 (32)]; 3 row blocks
  const RandomDense update(kWidth, kWidth + xw, rng), reset(kWidth, kWidth + xw, rng),
      candidate(kWidth, kWidth + xw, rng);
  const ly::GruWeights w{update.view, reset.view, candidate.view};
  const auto ce = random_values(u(n) * kWidth, rng), x = random_values(u(n) * u(xw), rng);
  const auto cat = concat_rows(n, {{ce.data(), kWidth}, {x.data(), xw}});
  const auto z = layer_ref(cat, n, update.view, Activation::kSigmoid);
  const auto r = layer_ref(cat, n, reset.view, Activation::kSigmoid);
  std::vector<float> rce(ce.size());
  for (std::size_t e = 0; e < ce.size(); ++e) rce[e] = r[e] * ce[e];
  const auto et = layer_ref(concat_rows(n, {{rce.data(), kWidth}, {x.data(), xw}}), n,
                            candidate.view, Activation::kTanh);
  std::vector<float> want(ce.size());
  for (std::size_t e = 0; e < ce.size(); ++e)
    want[e] = static_cast<float>((1.0 - d(z[e])) * d(ce[e]) + d(z[e]) * d(et[e]));

  std::vector<float> first;
  for (const int threads : {1, 2}) {
    Workspace ws(ly::gru_workspace_floats(n, xw));
    std::vector<float> got(want.size(), -1.f);
    ly::gru(got.data(), ce.data(), x.data(), xw, n, w, ws.data(), threads);
    INFO("threads " << threads);
    CHECK(ws.guard_intact());
    if (threads == 1) {
      check_close(got, want, "gru");
      first = got;
    } else {
      CHECK(got == first);
    }
  }
}

TEST_CASE("relay_learned equals the naive max over Linear(MLP([s_k, x_k - p_i]))",
          "[layers][relay]") {
  std::mt19937 rng(19);
  const int n = 64, m = 64, kk = 4;
  const RandomMlp mlp(kWidth + 3, {kWidth}, rng);
  const RandomDense out(kWidth, kWidth, rng);
  const ly::RelayPathWeights w{mlp.mlp, out.view};
  const auto p = random_points(n, rng, 20.f, 2.f), ref_xyz = random_points(m, rng, 20.f, 2.f);
  const auto state = random_values(u(m) * kWidth, rng);
  const auto nbr = knn(p, ref_xyz, kk);
  Rows pairs(kWidth + 3);
  for (std::size_t i = 0; i < u(n); ++i)
    for (std::size_t j = 0; j < u(kk); ++j) {
      const auto nb = u(nbr[i * u(kk) + j]);
      float rel[3];
      for (std::size_t c = 0; c < 3; ++c) rel[c] = ref_xyz[3 * nb + c] - p[3 * i + c];
      pairs.add({{&state[nb * kWidth], kWidth}, {rel, 3}});
    }
  const auto hidden = mlp_ref(pairs.data, pairs.rows(), mlp.mlp, Activation::kRelu);
  const auto want =
      max_ref(layer_ref(hidden, pairs.rows(), out.view, Activation::kNone), n, kk, kWidth);
  CHECK(std::any_of(want.begin(), want.end(),
                    [](float v) { return v < 0.f; }));  // no ReLU at the end

  Workspace ws(ly::relay_workspace_floats(n, kk));
  std::vector<float> got(want.size(), -1.f);
  ly::relay_learned(got.data(), p.data(), n, {ref_xyz.data(), state.data(), m, kWidth},
                    {nbr.data(), kk}, w, ws.data());
  CHECK(ws.guard_intact());
  check_close(got, want, "relay_learned");
}

TEST_CASE("relay_nearest copies the state of the first neighbour exactly", "[layers][relay]") {
  std::mt19937 rng(23);
  const int n = 64, m = 50, kk = 4;
  const auto state = random_values(u(m) * kWidth, rng);
  std::vector<k::Index> nbr(u(n) * u(kk));
  std::uniform_int_distribution<int> pick(0, m - 1);
  for (auto& i : nbr) i = pick(rng);
  std::vector<float> got(u(n) * kWidth, -1.f), want(got.size());
  for (std::size_t i = 0; i < u(n); ++i)
    std::copy_n(&state[u(nbr[i * u(kk)]) * kWidth], kWidth, &want[i * kWidth]);
  ly::relay_nearest(got.data(), n, state.data(), {nbr.data(), kk});
  CHECK(got == want);
}

TEST_CASE("pose_head equals the naive softmax pooling, linear layers and normalisation",
          "[layers][pose_head]") {
  std::mt19937 rng(29);
  for (const int n : {1, 64, 2048}) {
    const RandomDense hidden(256, kWidth, rng), rotation(4, 256, rng), translation(3, 256, rng);
    const ly::PoseHeadWeights w{hidden.view, rotation.view, translation.view};
    const auto embedding = random_values(u(n) * kWidth, rng),
               mask = random_values(u(n) * kWidth, rng, 3.f);
    const auto s =
        softmax_sum_ref(mask, 1, n, kWidth, [&](int, int i) { return &embedding[u(i) * kWidth]; });
    const auto h = layer_ref(s, 1, hidden.view,
                             Activation::kNone);  // no activation (dropout only in training)
    auto q = layer_ref(h, 1, rotation.view, Activation::kNone);
    const auto t = layer_ref(h, 1, translation.view, Activation::kNone);
    const double norm =
        std::sqrt(d(q[0]) * d(q[0]) + d(q[1]) * d(q[1]) + d(q[2]) * d(q[2]) + d(q[3]) * d(q[3]));
    for (float& v : q) v = static_cast<float>(d(v) / norm);
    std::vector<float> q_d(4, -1.f), t_d(3, -1.f);
    ly::pose_head(q_d.data(), t_d.data(), embedding.data(), mask.data(), n, w);
    INFO("n " << n);
    check_close(q_d, q, "pose head q_d");
    check_close(t_d, t, "pose head t_d");
  }
}
