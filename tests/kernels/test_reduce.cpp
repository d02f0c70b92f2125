// Reductions against their double-precision references, and exp_nonpositive against std::exp.
//
// Tolerances (error = |got - ref| / (1 + |ref|), the reference in double with std::exp):
//   max_over_neighbours            exact (a max rounds nothing)
//   softmax_weighted_sum           3e-6: float sums of k <= 64 terms of |w v| <= |v| ~ 1 (rounding
//                                  ~ sqrt(k) * 6e-8 each) plus exp_nonpositive's error < 3e-7
//                                  (worst seen 3.6e-7, AVX-512 build)
//   softmax_points_weighted_sum    3e-5: float sums over up to n = 2048 points (worst seen 2.9e-6)
// Layouts: the reductions are serial; the layers call them on blocks of rows inside their own
// parallel regions and with strided (column-slice) operands. Both are checked to give the very
// same bits as one contiguous call.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "kernels/fast_exp.hpp"
#include "kernels/parallel.hpp"
#include "kernels/reduce.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

std::size_t u(int v) { return static_cast<std::size_t>(v); }

// Rows of width c copied into rows of width ld at column `first` (the rest filled with `fill`).
std::vector<float> widen(const std::vector<float>& a, int c, int ld, int first, float fill) {
  const std::size_t rows = a.size() / u(c);
  std::vector<float> out(rows * u(ld), fill);
  for (std::size_t r = 0; r < rows; ++r)
    for (std::size_t ch = 0; ch < u(c); ++ch) out[r * u(ld) + u(first) + ch] = a[r * u(c) + ch];
  return out;
}

// Columns [first, first + c) of rows of width ld.
std::vector<float> narrow(const std::vector<float>& a, int c, int ld, int first) {
  const std::size_t rows = a.size() / u(ld);
  std::vector<float> out(rows * u(c));
  for (std::size_t r = 0; r < rows; ++r)
    for (std::size_t ch = 0; ch < u(c); ++ch) out[r * u(c) + ch] = a[r * u(ld) + u(first) + ch];
  return out;
}

}  // namespace

TEST_CASE("max_over_neighbours equals the reference exactly, contiguous and strided") {
  const auto [m, kk, c] =
      GENERATE(table<int, int, int>({{1, 1, 1}, {100, 32, 16}, {7, 5, 300}, {2048, 6, 64}}));
  const auto in = k::test::random_values(u(m) * u(kk) * u(c), 1u);
  std::vector<float> ref(u(m) * u(c)), out(ref.size(), -1.f);
  k::max_over_neighbours_reference(ref.data(), in.data(), m, kk, c);
  k::max_over_neighbours(out.data(), c, in.data(), c, m, kk, c);
  CHECK(out == ref);
  // In: a column slice at 5 of rows of width c + 9 (the other columns larger than any value);
  // out: a slice at 3 of rows of width c + 4.
  const auto wide_in = widen(in, c, c + 9, 5, 1e30f);
  std::vector<float> wide_out(u(m) * u(c + 4), -7.f);
  k::max_over_neighbours(wide_out.data() + 3, c + 4, wide_in.data() + 5, c + 9, m, kk, c);
  CHECK(narrow(wide_out, c, c + 4, 3) == ref);
  CHECK(narrow(wide_out, 3, c + 4, 0) == std::vector<float>(u(m) * 3, -7.f));
}

TEST_CASE("max_over_neighbours handles infinities and equal values") {
  const float inf = std::numeric_limits<float>::infinity();
  const std::vector<float> in = {-1.f, -inf, 2.f, -3.f, inf, 2.f};  // m = 1, k = 3, c = 2
  std::vector<float> out(2);
  k::max_over_neighbours(out.data(), 2, in.data(), 2, 1, 3, 2);
  CHECK(out == std::vector<float>{inf, 2.f});
}

TEST_CASE("softmax_weighted_sum matches the reference, per-pair and gathered values") {
  const auto [m, kk, c] = GENERATE(
      table<int, int, int>({{1, 1, 3}, {200, 6, 64}, {13, 32, 256}, {64, 4, 64}, {50, 64, 17}}));
  const int n = 40;
  const auto logits = k::test::random_values(u(m) * u(kk) * u(c), 2u, 3.f);
  const auto values_n = k::test::random_values(u(n) * u(c), 3u);  // one per point
  const auto idx = k::test::random_indices(u(m) * u(kk), n, 4u);
  std::vector<float> values(u(m) * u(kk) * u(c));  // the same values, gathered per pair
  for (std::size_t r = 0; r < idx.size(); ++r)
    for (std::size_t ch = 0; ch < u(c); ++ch)
      values[r * u(c) + ch] = values_n[u(idx[r]) * u(c) + ch];

  std::vector<float> ref(u(m) * u(c)), ref_gathered(ref.size()), pair(ref.size(), -1.f),
      gathered(ref.size(), -1.f);
  k::softmax_weighted_sum_reference(ref.data(), logits.data(), values.data(), nullptr, m, kk, c);
  k::softmax_weighted_sum_reference(ref_gathered.data(), logits.data(), values_n.data(), idx.data(),
                                    m, kk, c);
  CHECK(ref_gathered == ref);
  k::softmax_weighted_sum(pair.data(), c, logits.data(), c, values.data(), c, nullptr, m, kk, c);
  k::softmax_weighted_sum(gathered.data(), c, logits.data(), c, values_n.data(), c, idx.data(), m,
                          kk, c);
  const double err = k::test::max_rel_error(pair, ref);
  INFO("m " << m << ", k " << kk << ", c " << c << ": worst error " << err);
  CHECK(err <= 3e-6);
  CHECK(gathered == pair);  // the same arithmetic on the same values
}

TEST_CASE("softmax_weighted_sum on strided operands and in parallel blocks gives the same bits") {
  // The cost volume's use: logits a (rows, 64); values e_ij a column slice at 64 of
  // attn_in (rows, 128); out a slice of rows of width 64; blocks of 85 queries (k = 6).
  const int m = 1000, kk = 6, c = 64, n = 700;
  const auto logits = k::test::random_values(u(m) * u(kk) * u(c), 5u, 2.f);
  const auto values = k::test::random_values(u(m) * u(kk) * u(c), 6u);
  const auto values_n = k::test::random_values(u(n) * u(c), 7u);
  const auto idx = k::test::random_indices(u(m) * u(kk), n, 8u);
  for (const bool gathered : {false, true}) {
    const auto& v = gathered ? values_n : values;
    const k::Index* ix = gathered ? idx.data() : nullptr;
    std::vector<float> whole(u(m) * u(c));
    k::softmax_weighted_sum(whole.data(), c, logits.data(), c, v.data(), c, ix, m, kk, c);

    const auto wide_logits =
        widen(logits, c, c + 3, 1, 1e30f);  // huge neighbours: must not be read
    const auto wide_values = widen(v, c, 2 * c, c, std::numeric_limits<float>::quiet_NaN());
    for (const int threads : {1, 2}) {
      std::vector<float> wide_out(u(m) * u(c + 5), -7.f);
      const int per_block = 85, blocks = (m + per_block - 1) / per_block;
      k::parallel_for(blocks, threads, [&](int b, int /*thread*/) {
        const int i0 = b * per_block, count = std::min(per_block, m - i0);
        // Per-pair values of a block start at its first pair row; gathered ones are per point.
        const float* vb = wide_values.data() + c + (gathered ? 0 : u(i0) * u(kk) * u(2 * c));
        k::softmax_weighted_sum(wide_out.data() + u(i0) * u(c + 5) + 2, c + 5,
                                wide_logits.data() + u(i0) * u(kk) * u(c + 3) + 1, c + 3, vb, 2 * c,
                                ix == nullptr ? nullptr : ix + u(i0) * u(kk), count, kk, c);
      });
      INFO((gathered ? "gathered" : "per pair") << ", " << threads << " thread(s)");
      CHECK(narrow(wide_out, c, c + 5, 2) == whole);
      CHECK(narrow(wide_out, 2, c + 5, 0) == std::vector<float>(u(m) * 2, -7.f));
    }
  }
}

TEST_CASE("softmaxes are stable for large logits") {
  // exp(1000) overflows float; the stable form gives the plain average of equal logits and
  // the value of the dominant logit otherwise.
  const std::vector<float> logits = {1000.f, 1000.f, 1000.f,
                                     -1000.f};  // m = 1, k = 2, c = 2 (or n = 2)
  const std::vector<float> values = {1.f, 2.f, 3.f, 4.f};
  std::vector<float> out(2);
  k::softmax_weighted_sum(out.data(), 2, logits.data(), 2, values.data(), 2, nullptr, 1, 2, 2);
  CHECK(out[0] == Approx(2.f));
  CHECK(out[1] == Approx(2.f));
  k::softmax_points_weighted_sum(out.data(), logits.data(), values.data(), 2, 2);
  CHECK(out[0] == Approx(2.f));
  CHECK(out[1] == Approx(2.f));
  std::vector<float> ref(2);
  k::softmax_weighted_sum_reference(ref.data(), logits.data(), values.data(), nullptr, 1, 2, 2);
  CHECK(ref == std::vector<float>{2.f, 2.f});
}

TEST_CASE("softmax_weighted_sum with k = 1 returns the value itself") {
  const auto logits = k::test::random_values(50 * 64, 9u, 5.f);
  const auto values = k::test::random_values(50 * 64, 10u);
  std::vector<float> out(values.size());
  k::softmax_weighted_sum(out.data(), 64, logits.data(), 64, values.data(), 64, nullptr, 50, 1, 64);
  CHECK(out == values);
}

TEST_CASE("softmax_points_weighted_sum matches the reference") {
  const auto [n, c] = GENERATE(table<int, int>({{1, 64}, {64, 64}, {2048, 64}, {10, 256}, {7, 1}}));
  const auto logits = k::test::random_values(u(n) * u(c), 5u, 4.f);
  const auto values = k::test::random_values(u(n) * u(c), 6u);
  std::vector<float> ref(u(c)), out(ref.size());
  k::softmax_points_weighted_sum_reference(ref.data(), logits.data(), values.data(), n, c);
  k::softmax_points_weighted_sum(out.data(), logits.data(), values.data(), n, c);
  const double err = k::test::max_rel_error(out, ref);
  INFO("n " << n << ", c " << c << ": worst error " << err);
  CHECK(err <= 3e-5);
}

TEST_CASE("the softmax kernels reject bad sizes, and c = 0 is a no-op") {
  std::vector<float> a(300 * 4, 0.f), out(300, -1.f);
  const int over = k::kReduceMaxChannels + 1;
  CHECK_THROWS_AS(k::softmax_weighted_sum(out.data(), over, a.data(), over, a.data(), over, nullptr,
                                          1, 1, over),
                  std::invalid_argument);
  CHECK_THROWS_AS(
      k::softmax_weighted_sum(out.data(), 4, a.data(), 4, a.data(), 4, nullptr, 1, 0, 4),
      std::invalid_argument);
  CHECK_THROWS_AS(
      k::softmax_weighted_sum(out.data(), 4, a.data(), 4, a.data(), 4, nullptr, 1, 2, -1),
      std::invalid_argument);
  CHECK_THROWS_AS(k::softmax_points_weighted_sum(out.data(), a.data(), a.data(), 1, over),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::softmax_points_weighted_sum(out.data(), a.data(), a.data(), 0, 4),
                  std::invalid_argument);
  CHECK_NOTHROW(k::softmax_weighted_sum(out.data(), 4, a.data(), 4, a.data(), 4, nullptr, 3, 2, 0));
  CHECK_NOTHROW(k::softmax_points_weighted_sum(out.data(), a.data(), a.data(), 3, 0));
  CHECK(out == std::vector<float>(300, -1.f));
}

TEST_CASE("exp_nonpositive matches std::exp on x <= 0") {
  double worst = 0;
  for (int i = 0; i <= 2000000; ++i) {
    const float x = -90.f * static_cast<float>(i) / 2000000.f;
    const double want = std::exp(static_cast<double>(x));
    const double got = k::exp_nonpositive(x);
    if (x >= -87.f)
      worst = std::max(worst, std::fabs(got - want) / want);
    else
      REQUIRE(got <= 2e-38);  // clamped at e^-87
  }
  INFO("worst relative error " << worst);
  CHECK(worst < 3e-7);
  CHECK(k::exp_nonpositive(0.f) == 1.f);
  CHECK(k::exp_nonpositive(-0.f) == 1.f);
  CHECK(k::exp_nonpositive(-1000.f) <= 2e-38f);
  CHECK(k::exp_nonpositive(-std::numeric_limits<float>::infinity()) <= 2e-38f);
}
