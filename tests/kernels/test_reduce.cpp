// Max and softmax reductions against double-precision references.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "kernels/reduce.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

void check_close(const std::vector<float>& a, const std::vector<float>& b, float tol = 1e-5f) {
  REQUIRE(a.size() == b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    INFO("element " << i);
    CHECK(std::abs(a[i] - b[i]) <= tol * (1.f + std::abs(b[i])));
  }
}

}  // namespace

TEST_CASE("max_over_neighbours matches the reference, any thread count") {
  const auto [m, kk, C] = GENERATE(table<int, int, int>({{1, 1, 1}, {100, 32, 16}, {7, 5, 300}}));
  const auto in = k::test::random_values(static_cast<std::size_t>(m) * kk * C, 1u);
  std::vector<float> ref(static_cast<std::size_t>(m) * C), one(ref.size()), two(ref.size());
  k::max_over_neighbours_reference(ref.data(), in.data(), m, kk, C);
  k::max_over_neighbours(one.data(), in.data(), m, kk, C, 1);
  k::max_over_neighbours(two.data(), in.data(), m, kk, C, 2);
  CHECK(one == ref);
  CHECK(two == ref);
}

TEST_CASE("softmax_weighted_sum matches the reference and its gathered form") {
  const auto [m, kk, C] = GENERATE(table<int, int, int>({{1, 1, 3}, {200, 6, 64}, {13, 32, 300}}));
  const int n = 40;
  const auto logits = k::test::random_values(static_cast<std::size_t>(m) * kk * C, 2u, 3.f);
  const auto values_n = k::test::random_values(static_cast<std::size_t>(n) * C, 3u);
  std::vector<k::Index> idx(static_cast<std::size_t>(m) * kk);
  std::mt19937 rng(4u);
  for (auto& i : idx) i = std::uniform_int_distribution<int>(0, n - 1)(rng);
  std::vector<float> values(static_cast<std::size_t>(m) * kk * C);  // values gathered by idx
  for (std::size_t r = 0; r < idx.size(); ++r)
    for (int c = 0; c < C; ++c) values[r * C + c] = values_n[static_cast<std::size_t>(idx[r]) * C + c];
  std::vector<float> ref(static_cast<std::size_t>(m) * C), one(ref.size()), two(ref.size()), gathered(ref.size());
  k::softmax_weighted_sum_reference(ref.data(), logits.data(), values.data(), m, kk, C);
  k::softmax_weighted_sum(one.data(), logits.data(), values.data(), m, kk, C, 1);
  k::softmax_weighted_sum(two.data(), logits.data(), values.data(), m, kk, C, 2);
  k::softmax_weighted_sum_gathered(gathered.data(), logits.data(), values_n.data(), idx.data(), m, kk, C, 2);
  check_close(one, ref);
  CHECK(two == one);
  CHECK(gathered == one);
}

TEST_CASE("softmaxes are stable for large logits") {
  // exp(1000) overflows float; the stable form gives the plain average of equal logits and
  // picks the dominant one otherwise.
  const std::vector<float> logits = {1000.f, 1000.f, 1000.f, -1000.f};  // m=1, k=2, C=2
  const std::vector<float> values = {1.f, 2.f, 3.f, 4.f};
  std::vector<float> out(2);
  k::softmax_weighted_sum(out.data(), logits.data(), values.data(), 1, 2, 2, 1);
  CHECK(out[0] == Approx(2.f));
  CHECK(out[1] == Approx(2.f));
  k::softmax_points_weighted_sum(out.data(), logits.data(), values.data(), 2, 2);
  CHECK(out[0] == Approx(2.f));
  CHECK(out[1] == Approx(2.f));
}

TEST_CASE("softmax_points_weighted_sum matches the reference") {
  const auto [n, C] = GENERATE(table<int, int>({{1, 64}, {64, 64}, {2048, 64}, {10, 700}}));
  const auto logits = k::test::random_values(static_cast<std::size_t>(n) * C, 5u, 4.f);
  const auto values = k::test::random_values(static_cast<std::size_t>(n) * C, 6u);
  std::vector<float> ref(static_cast<std::size_t>(C)), out(ref.size());
  k::softmax_points_weighted_sum_reference(ref.data(), logits.data(), values.data(), n, C);
  k::softmax_points_weighted_sum(out.data(), logits.data(), values.data(), n, C);
  check_close(out, ref, 1e-4f);
}
