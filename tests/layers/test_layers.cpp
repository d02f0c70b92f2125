// Composite layers against plain references: the grid kNN against kernels::knn_reference (exact
// equality, ties included), and the split-first-layer kernels against the concatenated form.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "kernels/knn.hpp"
#include "kernels/layers/cost_volume.hpp"
#include "kernels/layers/dense.hpp"
#include "kernels/layers/fast_exp.hpp"
#include "kernels/layers/grid_knn.hpp"
#include "kernels/layers/set_upconv.hpp"

namespace {

std::vector<float> random_points(int n, std::mt19937& rng, float extent, float height) {
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> xyz(3 * static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    xyz[3 * static_cast<std::size_t>(i)] = extent * u(rng);
    xyz[3 * static_cast<std::size_t>(i) + 1] = height * u(rng);
    xyz[3 * static_cast<std::size_t>(i) + 2] = extent * u(rng);
  }
  return xyz;
}

void check_grid_equals_reference(const std::vector<float>& xyz, const std::vector<float>& queries, int k, int threads) {
  const int n = static_cast<int>(xyz.size() / 3), m = static_cast<int>(queries.size() / 3);
  dslo::layers::GridKnn grid;
  grid.reserve(n);
  grid.set_points(xyz.data(), n);
  std::vector<std::int32_t> got(static_cast<std::size_t>(m) * static_cast<std::size_t>(k)), want(got.size());
  grid.search(got.data(), queries.data(), m, k, threads);
  dslo::kernels::knn_reference(want.data(), nullptr, queries.data(), m, xyz.data(), n, k);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < got.size(); ++i) differ += got[i] != want[i];
  INFO("n " << n << ", m " << m << ", k " << k << ": " << differ << " indices differ");
  CHECK(differ == 0);
}

// A random dense layer (out, in) with bias.
struct RandomDense {
  std::vector<float> w, b;
  dslo::layers::Dense view;
  RandomDense(int out, int in, std::mt19937& rng) : w(static_cast<std::size_t>(out * in)), b(static_cast<std::size_t>(out)) {
    std::uniform_real_distribution<float> u(-0.5f, 0.5f);
    for (float& v : w) v = u(rng);
    for (float& v : b) v = u(rng);
    view = {w.data(), b.data(), out, in, in};
  }
};

// Plain y = relu(W x + b) in double.
std::vector<float> naive_layer(const std::vector<float>& x, int rows, const RandomDense& d, bool relu) {
  std::vector<float> y(static_cast<std::size_t>(rows * d.view.out));
  for (int r = 0; r < rows; ++r)
    for (int o = 0; o < d.view.out; ++o) {
      double acc = d.b[static_cast<std::size_t>(o)];
      for (int i = 0; i < d.view.in; ++i)
        acc += static_cast<double>(d.w[static_cast<std::size_t>(o * d.view.in + i)]) *
               static_cast<double>(x[static_cast<std::size_t>(r * d.view.in + i)]);
      y[static_cast<std::size_t>(r * d.view.out + o)] = relu ? std::max(0.f, static_cast<float>(acc)) : static_cast<float>(acc);
    }
  return y;
}

}  // namespace

TEST_CASE("grid kNN equals the brute-force reference, ties included", "[layers][knn]") {
  std::mt19937 rng(3);
  SECTION("scan-like sets, queries inside and outside") {
    for (const int n : {1, 7, 64, 1000, 8192}) {
      const auto xyz = random_points(n, rng, 30.f, 2.f);
      auto queries = random_points(300, rng, 35.f, 3.f);  // some outside the grid
      queries.insert(queries.end(), xyz.begin(), xyz.begin() + std::min<std::ptrdiff_t>(90, 3 * n));  // members
      for (const int k : {1, 4, 8, 32}) check_grid_equals_reference(xyz, queries, k, 2);
    }
  }
  SECTION("duplicates and lattice ties") {
    std::vector<float> xyz;
    for (int x = 0; x < 12; ++x)
      for (int z = 0; z < 12; ++z)
        for (int rep = 0; rep < 3; ++rep) xyz.insert(xyz.end(), {0.5f * x, 0.f, 0.5f * z});  // exact duplicates
    std::vector<float> queries = {1.25f, 0.f, 1.25f, 0.f, 0.f, 0.f, 2.5f, 0.f, 2.5f, -1.f, 0.f, 7.f};
    for (const int k : {1, 3, 5, 16, 40}) check_grid_equals_reference(xyz, queries, k, 1);
  }
  SECTION("degenerate extents: a line and a single point") {
    std::vector<float> line;
    for (int i = 0; i < 500; ++i) line.insert(line.end(), {0.f, 0.01f * static_cast<float>(i), 0.f});
    check_grid_equals_reference(line, {0.f, 1.f, 0.f, 3.f, 2.f, 1.f}, 8, 1);
    check_grid_equals_reference({1.f, 2.f, 3.f}, {0.f, 0.f, 0.f}, 3, 1);  // k > n pads with the nearest
  }
  SECTION("thread count does not change the result") {
    const auto xyz = random_points(4096, rng, 30.f, 2.f);
    const auto queries = random_points(1000, rng, 30.f, 2.f);
    dslo::layers::GridKnn grid;
    grid.reserve(4096);
    grid.set_points(xyz.data(), 4096);
    std::vector<std::int32_t> one(1000 * 16), two(one.size());
    grid.search(one.data(), queries.data(), 1000, 16, 1);
    grid.search(two.data(), queries.data(), 1000, 16, 2);
    CHECK(one == two);
  }
}

TEST_CASE("dense layers match a double-precision reference and ignore the thread count", "[layers][dense]") {
  std::mt19937 rng(5);
  const int rows = 300, in = 45, out = 70;
  RandomDense d(out, in, rng);
  std::vector<float> x(static_cast<std::size_t>(rows * in));
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  for (float& v : x) v = u(rng);
  const auto want = naive_layer(x, rows, d, true);
  std::vector<float> one(want.size()), two(want.size());
  dslo::layers::dense_parallel(one.data(), out, x.data(), in, rows, d.view, dslo::layers::Activation::kRelu, false, 1);
  dslo::layers::dense_parallel(two.data(), out, x.data(), in, rows, d.view, dslo::layers::Activation::kRelu, false, 2);
  CHECK(one == two);
  for (std::size_t i = 0; i < want.size(); ++i) REQUIRE(std::fabs(one[i] - want[i]) < 1e-4f);
  // A split first layer: W [a, b] = W_a a + W_b b.
  const int wa = 20;
  std::vector<float> a(static_cast<std::size_t>(rows * wa)), b(static_cast<std::size_t>(rows * (in - wa)));
  for (int r = 0; r < rows; ++r)
    for (int i = 0; i < in; ++i)
      (i < wa ? a[static_cast<std::size_t>(r * wa + i)] : b[static_cast<std::size_t>(r * (in - wa) + i - wa)]) =
          x[static_cast<std::size_t>(r * in + i)];
  std::vector<float> split(want.size());
  dslo::layers::Dense part_a = d.view.columns(0, wa);
  part_a.bias = d.view.bias;
  dslo::layers::linear(split.data(), out, a.data(), wa, rows, part_a, false);
  dslo::layers::linear(split.data(), out, b.data(), in - wa, rows, d.view.columns(wa, in - wa), true);
  dslo::layers::activate(split.data(), out, rows, out, dslo::layers::Activation::kRelu);
  for (std::size_t i = 0; i < want.size(); ++i) REQUIRE(std::fabs(split[i] - want[i]) < 1e-4f);
}

TEST_CASE("set upconv with its split first layer equals the concatenated form", "[layers][upconv]") {
  std::mt19937 rng(11);
  const int n = 200, m = 50, k = 8, c = 16;
  RandomDense p0(128, 67, rng), p1(64, 128, rng), pt(64, 64 + c, rng);
  dslo::layers::SetUpconvWeights w;
  w.pair.depth = 2;
  w.pair.layer[0] = p0.view;
  w.pair.layer[1] = p1.view;
  w.point.depth = 1;
  w.point.layer[0] = pt.view;
  const auto fine = random_points(n, rng, 10.f, 1.f), coarse = random_points(m, rng, 10.f, 1.f);
  std::vector<float> feat(static_cast<std::size_t>(n * c)), h(static_cast<std::size_t>(m * 64));
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  for (float& v : feat) v = u(rng);
  for (float& v : h) v = u(rng);
  std::vector<std::int32_t> nbr(static_cast<std::size_t>(n * k));
  dslo::kernels::knn_reference(nbr.data(), nullptr, fine.data(), n, coarse.data(), m, k);

  std::vector<float> got(static_cast<std::size_t>(n * 64));
  std::vector<float> ws(dslo::layers::set_upconv_workspace_floats(m, k, c, 2));
  dslo::layers::set_upconv(got.data(), fine.data(), feat.data(), c, n, coarse.data(), h.data(), m, nbr.data(), k, w, ws.data(), 2);

  // Reference: build [h_k, x_k - x_i] per pair, two layers, max over k, [max, F_i], one layer.
  std::vector<float> pairs(static_cast<std::size_t>(n * k * 67));
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k; ++j) {
      const auto nb = static_cast<std::size_t>(nbr[static_cast<std::size_t>(i * k + j)]);
      float* row = pairs.data() + static_cast<std::size_t>((i * k + j) * 67);
      std::copy(h.begin() + static_cast<std::ptrdiff_t>(nb * 64), h.begin() + static_cast<std::ptrdiff_t>(nb * 64 + 64), row);
      for (int d = 0; d < 3; ++d) row[64 + d] = coarse[3 * nb + static_cast<std::size_t>(d)] - fine[static_cast<std::size_t>(3 * i + d)];
    }
  const auto l1 = naive_layer(naive_layer(pairs, n * k, p0, true), n * k, p1, true);
  std::vector<float> point_in(static_cast<std::size_t>(n * (64 + c)));
  for (int i = 0; i < n; ++i)
    for (int ch = 0; ch < 64; ++ch) {
      float best = l1[static_cast<std::size_t>(i * k * 64 + ch)];
      for (int j = 1; j < k; ++j) best = std::max(best, l1[static_cast<std::size_t>((i * k + j) * 64 + ch)]);
      point_in[static_cast<std::size_t>(i * (64 + c) + ch)] = best;
      if (ch < c) point_in[static_cast<std::size_t>(i * (64 + c) + 64 + ch)] = feat[static_cast<std::size_t>(i * c + ch)];
    }
  const auto want = naive_layer(point_in, n, pt, true);
  double worst = 0;
  for (std::size_t i = 0; i < want.size(); ++i) worst = std::max(worst, std::fabs(static_cast<double>(got[i] - want[i])));
  INFO("max abs error " << worst);
  CHECK(worst < 1e-3);
}

TEST_CASE("exp_nonpositive matches std::exp on x <= 0", "[layers][exp]") {
  double worst = 0;
  for (int i = 0; i <= 2000000; ++i) {
    const float x = -90.f * static_cast<float>(i) / 2000000.f;
    const double want = std::exp(static_cast<double>(x));
    const double got = dslo::layers::exp_nonpositive(x);
    if (x >= -87.f) worst = std::max(worst, std::fabs(got - want) / want);
    else REQUIRE(got <= 2e-38);  // clamped at e^-87
  }
  INFO("worst relative error " << worst);
  CHECK(worst < 3e-7);
  CHECK(dslo::layers::exp_nonpositive(0.f) == 1.f);
  CHECK(dslo::layers::exp_nonpositive(-1000.f) <= 2e-38f);
}
