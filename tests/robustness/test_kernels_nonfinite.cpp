// Kernels fed what a non-finite or absurd pose produces (issue 10, defect 2): NaN, infinite and
// huge coordinates must give in-range indices and no undefined float -> int conversion (the
// sanitizer build, scripts/sanitize.sh, runs these with UBSan).
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "kernels/fast_exp.hpp"
#include "kernels/knn.hpp"

namespace {

std::vector<float> random_cloud(int n, float extent, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-extent, extent);
  std::vector<float> xyz(3 * static_cast<std::size_t>(n));
  for (float& v : xyz) v = u(rng);
  return xyz;
}

}  // namespace

TEST_CASE("GridKnn: a non-finite query gets a full row of in-range indices", "[robustness]") {
  const int n = 500, k = 16;
  const auto xyz = random_cloud(n, 20.f, 1);
  dslo::kernels::GridKnn grid;
  grid.reserve(n);
  grid.set_points(xyz.data(), n);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  const float queries[][3] = {{nan, 0.f, 0.f},    {0.f, nan, nan},        {inf, 1.f, 2.f},
                              {-inf, -inf, -inf}, {1e30f, -1e30f, 3e38f}, {1.f, 2.f, 3.f}};
  for (const auto& q : queries) {
    INFO("query " << q[0] << " " << q[1] << " " << q[2]);
    std::vector<std::int32_t> out(k, -1);  // -1: an entry the search left unwritten
    grid.search(out.data(), q, 1, k, 1);
    for (const std::int32_t i : out) {
      CHECK(i >= 0);
      CHECK(i < n);
    }
  }
  // A finite query is unchanged by the guard: the exact reference.
  std::vector<std::int32_t> got(k), want(k);
  grid.search(got.data(), queries[5], 1, k, 1);
  dslo::kernels::knn_reference(want.data(), nullptr, queries[5], 1, xyz.data(), n, k);
  CHECK(got == want);
}

TEST_CASE("GridKnn: sets and queries of huge finite coordinates stay exact", "[robustness]") {
  // A few points at +-1e37 among ordinary ones: the grid's extent overflows int arithmetic.
  const int n = 300, k = 8;
  auto xyz = random_cloud(n, 15.f, 2);
  xyz[0] = 1e37f;
  xyz[4] = -1e37f;
  xyz[3 * 7 + 2] = 3e38f;
  dslo::kernels::GridKnn grid;
  grid.reserve(n);
  grid.set_points(xyz.data(), n);
  const float queries[] = {0.f, 0.f, 0.f, 1e37f, 0.f, 0.f, -2e38f, 5.f, 1.f, 3.f, -4.f, 2.f};
  std::vector<std::int32_t> got(4 * k, -1), want(4 * k);
  grid.search(got.data(), queries, 4, k, 1);
  dslo::kernels::knn_reference(want.data(), nullptr, queries, 4, xyz.data(), n, k);
  CHECK(got == want);
}

TEST_CASE("exp_nonpositive: NaN stays NaN, out-of-contract input stays defined", "[robustness]") {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  CHECK(std::isnan(dslo::kernels::exp_nonpositive(nan)));
  const float at_minus_inf =
      dslo::kernels::exp_nonpositive(-std::numeric_limits<float>::infinity());
  CHECK(at_minus_inf >= 0.f);
  CHECK(at_minus_inf < 1e-37f);
  CHECK(!(dslo::kernels::exp_nonpositive(1e30f) < 1.f));  // x > 0 is outside the contract
  // Inside the contract the guard changes nothing: relative error below 3e-7 (kernels README).
  for (float x = -87.f; x <= 0.f; x += 0.37f) {
    const double want = std::exp(static_cast<double>(x));
    CHECK(std::fabs(static_cast<double>(dslo::kernels::exp_nonpositive(x)) - want) <= 3e-7 * want);
  }
}
