// MLP chains and the split-first-layer pair MLP against a naive reference on the concatenation.
#include <catch2/catch.hpp>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "kernels/mlp.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

// Owns the weights of an MLP with the given widths (in, w0, w1, ...).
struct Mlp {
  std::vector<std::vector<float>> w, b;
  std::vector<k::DenseLayer> layers;
  Mlp(std::vector<int> widths, std::uint32_t seed) {
    for (std::size_t l = 1; l < widths.size(); ++l) {
      const int in = widths[l - 1], out = widths[l];
      w.push_back(k::test::random_values(static_cast<std::size_t>(in) * out, seed + 2 * l,
                                         1.f / std::sqrt(static_cast<float>(in))));
      b.push_back(k::test::random_values(static_cast<std::size_t>(out), seed + 2 * l + 1, 0.1f));
    }
    for (std::size_t l = 0; l < w.size(); ++l) {
      layers.push_back({w[l].data(), b[l].data(), widths[l + 1], widths[l]});
    }
  }
  int num() const { return static_cast<int>(layers.size()); }
  int out() const { return layers.back().out; }
};

void check_close(const std::vector<float>& a, const std::vector<float>& b, float tol = 1e-4f) {
  REQUIRE(a.size() == b.size());
  float worst = 0.f;
  for (std::size_t i = 0; i < a.size(); ++i) worst = std::max(worst, std::abs(a[i] - b[i]) / (1.f + std::abs(b[i])));
  CHECK(worst <= tol);
}

std::vector<float> forward(const Mlp& mlp, const std::vector<float>& in, int rows,
                           k::LastActivation last, int threads) {
  std::vector<float> ws(k::mlp_workspace_floats(mlp.layers.data(), mlp.num(), threads));
  std::vector<float> out(static_cast<std::size_t>(rows) * mlp.out(), -7.f);
  k::mlp_forward(out.data(), in.data(), 0, rows, mlp.layers.data(), mlp.num(), last, ws.data(), threads);
  return out;
}

std::vector<float> reference(const Mlp& mlp, const std::vector<float>& in, int rows, k::LastActivation last) {
  std::vector<float> out(static_cast<std::size_t>(rows) * mlp.out());
  k::mlp_reference(out.data(), in.data(), rows, mlp.layers.data(), mlp.num(), last);
  return out;
}

}  // namespace

TEST_CASE("mlp_forward matches the reference and is identical for 1 and 2 threads") {
  const auto [rows, widths] = GENERATE(table<int, std::vector<int>>({
      {1, {6, 8, 8, 16}}, {255, {6, 8, 8, 16}}, {1000, {35, 32, 32, 64}}, {777, {42, 128, 64, 64}}}));
  const Mlp mlp(widths, 17u);
  const auto in = k::test::random_values(static_cast<std::size_t>(rows) * widths[0], 18u);
  for (const auto last : {k::LastActivation::kRelu, k::LastActivation::kNone}) {
    const auto one = forward(mlp, in, rows, last, 1);
    check_close(one, reference(mlp, in, rows, last));
    CHECK(forward(mlp, in, rows, last, 2) == one);
    CHECK(forward(mlp, in, rows, last, 3) == one);
  }
}

TEST_CASE("mlp_forward with kNone keeps negative outputs, kRelu clamps them") {
  const Mlp mlp({4, 3}, 5u);
  const auto in = k::test::random_values(400, 6u);
  const auto linear = forward(mlp, in, 100, k::LastActivation::kNone, 1);
  const auto relu = forward(mlp, in, 100, k::LastActivation::kRelu, 1);
  CHECK(std::any_of(linear.begin(), linear.end(), [](float v) { return v < 0.f; }));
  CHECK(std::all_of(relu.begin(), relu.end(), [](float v) { return v >= 0.f; }));
}

TEST_CASE("mlp_forward reads a strided input") {
  const Mlp mlp({3, 5}, 8u);
  const auto wide = k::test::random_values(10 * 7, 9u);  // rows of 7, the first 3 used
  std::vector<float> narrow;
  for (int r = 0; r < 10; ++r) narrow.insert(narrow.end(), wide.begin() + 7 * r, wide.begin() + 7 * r + 3);
  std::vector<float> ws(k::mlp_workspace_floats(mlp.layers.data(), 1, 1)), out(50);
  k::mlp_forward(out.data(), wide.data(), 7, 10, mlp.layers.data(), 1, k::LastActivation::kRelu, ws.data(), 1);
  CHECK(out == forward(mlp, narrow, 10, k::LastActivation::kRelu, 1));
}

TEST_CASE("pair_mlp_forward equals the MLP on the concatenated pair input") {
  // The level-0 cost-volume embedding shape: [G_ij (10, per pair), f_i (16, per query),
  // g_j (16, per neighbour)], MLP [128, 64, 64]; plus other part mixes.
  const auto [m, kk, n] = GENERATE(table<int, int, int>({{300, 6, 200}, {37, 32, 90}, {1, 1, 1}}));
  const Mlp mlp({42, 128, 64, 64}, 30u);
  const auto geo = k::test::random_values(static_cast<std::size_t>(m) * kk * 10, 31u);
  const auto f = k::test::random_values(static_cast<std::size_t>(m) * 16, 32u);
  const auto g = k::test::random_values(static_cast<std::size_t>(n) * 16, 33u);
  std::vector<k::Index> idx(static_cast<std::size_t>(m) * kk);
  std::mt19937 rng(34u);
  for (auto& i : idx) i = std::uniform_int_distribution<int>(0, n - 1)(rng);
  const k::InputPart parts[] = {{k::PartSource::kPerPair, geo.data(), 10, 0, 0},
                                {k::PartSource::kPerQuery, f.data(), 16, 10, 0},
                                {k::PartSource::kPerNeighbour, g.data(), 16, 26, 0}};
  std::vector<float> concat(static_cast<std::size_t>(m) * kk * 42);
  k::concat_pair_input(concat.data(), 42, parts, 3, idx.data(), m, kk, 1);
  const auto expected = reference(mlp, concat, m * kk, k::LastActivation::kRelu);
  std::vector<float> first;
  for (const int threads : {1, 2}) {
    std::vector<float> ws(k::pair_mlp_workspace_floats(parts, 3, m, n, mlp.layers.data(), mlp.num(), threads));
    std::vector<float> out(static_cast<std::size_t>(m) * kk * 64, -3.f);
    k::pair_mlp_forward(out.data(), parts, 3, idx.data(), m, kk, n, mlp.layers.data(), mlp.num(),
                        k::LastActivation::kRelu, ws.data(), threads);
    check_close(out, expected);
    if (threads == 1) first = out; else CHECK(out == first);
  }
}

TEST_CASE("pair_mlp_forward: an omitted part is a zero input, one layer, per-query only") {
  const int m = 50, kk = 4;
  const Mlp mlp({67, 64}, 40u);  // relay-like: [c_k (64, per neighbour), x_k - p_i (3, per pair)]
  const auto rel = k::test::random_values(static_cast<std::size_t>(m) * kk * 3, 41u);
  const k::InputPart parts[] = {{k::PartSource::kPerPair, rel.data(), 3, 64, 0}};
  std::vector<float> concat(static_cast<std::size_t>(m) * kk * 67);
  k::concat_pair_input(concat.data(), 67, parts, 1, nullptr, m, kk, 1);  // zeros in 0..63
  std::vector<float> ws(k::pair_mlp_workspace_floats(parts, 1, m, 0, mlp.layers.data(), 1, 2));
  std::vector<float> out(static_cast<std::size_t>(m) * kk * 64);
  k::pair_mlp_forward(out.data(), parts, 1, nullptr, m, kk, 0, mlp.layers.data(), 1,
                      k::LastActivation::kNone, ws.data(), 2);
  check_close(out, reference(mlp, concat, m * kk, k::LastActivation::kNone));

  // k == 1, two per-query parts: a point-wise Linear over [a, b] without building it.
  const Mlp gate({70, 64}, 42u);
  const auto a = k::test::random_values(static_cast<std::size_t>(m) * 64, 43u);
  const auto b = k::test::random_values(static_cast<std::size_t>(m) * 6, 44u);
  const k::InputPart point_parts[] = {{k::PartSource::kPerQuery, a.data(), 64, 0, 0},
                                      {k::PartSource::kPerQuery, b.data(), 6, 64, 0}};
  std::vector<float> cat(static_cast<std::size_t>(m) * 70);
  k::concat_pair_input(cat.data(), 70, point_parts, 2, nullptr, m, 1, 1);
  std::vector<float> ws2(k::pair_mlp_workspace_floats(point_parts, 2, m, 0, gate.layers.data(), 1, 1));
  std::vector<float> out2(static_cast<std::size_t>(m) * 64);
  k::pair_mlp_forward(out2.data(), point_parts, 2, nullptr, m, 1, 0, gate.layers.data(), 1,
                      k::LastActivation::kNone, ws2.data(), 1);
  check_close(out2, reference(gate, cat, m, k::LastActivation::kNone));
}

TEST_CASE("mlp kernels reject layers that do not chain") {
  const Mlp a({4, 8}, 1u), b({5, 3}, 2u);
  const k::DenseLayer bad[] = {a.layers[0], b.layers[0]};
  std::vector<float> ws(1000), in(40), out(40);
  CHECK_THROWS_AS(k::mlp_forward(out.data(), in.data(), 0, 10, bad, 2, k::LastActivation::kRelu, ws.data(), 1),
                  std::invalid_argument);
}

TEST_CASE("mlp kernels leave the caller's OpenMP thread count alone") {
  // Their parallel regions take num_threads per call; nothing may change the caller's setting.
  const Mlp mlp({8, 16}, 3u);
  const auto in = k::test::random_values(8 * 600, 4u);
  const int before = omp_get_max_threads();
  for (const int threads : {1, 2}) {
    forward(mlp, in, 600, k::LastActivation::kRelu, threads);
    CHECK(omp_get_max_threads() == before);
  }
}
