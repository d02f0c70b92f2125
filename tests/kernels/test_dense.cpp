// Dense layers and MLP chains against dense_reference (double accumulation, naive loops).
//
// Tolerance: max |got - ref| / (1 + |ref|) <= 1e-5. Weights are scaled by 1/sqrt(in) so every
// activation stays O(1); a float dot product of `in` terms then errs by ~sqrt(in) * 6e-8, and a
// chain of three layers by a few times that (worst seen 1.8e-6, AVX-512 build, in = 1024).
// Thread counts: every parallel result must be bit-identical for 1, 2 and 3 threads.
#include <catch2/catch.hpp>

#include <atomic>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/dense.hpp"
#include "kernels/fast_exp.hpp"
#include "kernels/narrow_mlp.hpp"
#include "kernels/parallel.hpp"
#include "kernels/reduce.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;
using k::Activation;

namespace {

std::size_t u(int v) { return static_cast<std::size_t>(v); }

constexpr double kTol = 1e-5;
constexpr float kUntouched = -12345.f;

// Owns the weights of one random layer (out, in), optionally stored with a row stride ld > in,
// and W^T as the network binds it (weight_t: the libxsmm product's operand, in a libxsmm build).
struct Layer {
  std::vector<float> w, b, wt;
  k::Dense view;
  Layer(int out, int in, std::uint32_t seed, bool bias = true, int ld = 0)
      : w(k::test::random_values(u(out) * u(ld > 0 ? ld : in), seed,
                                 1.f / std::sqrt(static_cast<float>(in)))),
        b(bias ? k::test::random_values(u(out), seed + 1000u, 0.1f) : std::vector<float>()),
        wt(k::test::transposed(w, out, in, ld)) {
    view = {w.data(), bias ? b.data() : nullptr, out, in, ld, wt.data()};
  }
  /// The same layer without weight_t: Eigen's product in any build.
  [[nodiscard]] k::Dense eigen() const {
    k::Dense d = view;
    d.weight_t = nullptr;
    return d;
  }
};

// Owns an MLP with the given widths (in, w0, w1, ...).
struct Chain {
  std::vector<Layer> layers;
  k::Mlp mlp;
  Chain(const std::vector<int>& widths, std::uint32_t seed) {
    layers.reserve(widths.size());
    for (std::size_t l = 1; l < widths.size(); ++l)
      layers.emplace_back(widths[l], widths[l - 1], seed + 17u * static_cast<std::uint32_t>(l));
    mlp.depth = static_cast<int>(layers.size());
    for (std::size_t l = 0; l < layers.size(); ++l) mlp.layer[l] = layers[l].view;
  }
};

std::vector<float> reference(const std::vector<float>& x, int ld_x, int rows, const k::Dense& w,
                             Activation act) {
  std::vector<float> y(u(rows) * u(w.out));
  k::dense_reference(y.data(), x.data(), ld_x, rows, w, act);
  return y;
}

std::vector<float> reference(const std::vector<float>& x, int rows, const k::Mlp& m,
                             Activation act) {
  std::vector<float> y = x;
  int ld = m.in();
  for (int l = 0; l < m.depth; ++l) {
    y = reference(y, ld, rows, m.layer[l], act);
    ld = m.layer[l].out;
  }
  return y;
}

// Columns [first, first + cols) of rows of width ld.
std::vector<float> columns(const std::vector<float>& a, int ld, int first, int cols) {
  std::vector<float> out(a.size() / u(ld) * u(cols));
  for (std::size_t r = 0; r < a.size() / u(ld); ++r)
    for (std::size_t c = 0; c < u(cols); ++c) out[r * u(cols) + c] = a[r * u(ld) + u(first) + c];
  return out;
}

void check_close(const std::vector<float>& got, const std::vector<float>& want, double tol = kTol) {
  const double err = k::test::max_rel_error(got, want);
  INFO("worst error " << err << " (tolerance " << tol << ")");
  CHECK(err <= tol);
}

const Activation kAll[] = {Activation::kNone, Activation::kRelu, Activation::kSigmoid,
                           Activation::kTanh};

}  // namespace

TEST_CASE("dense_reference is the plain formula") {
  // y = act(W x + b), W (2, 3) row-major with a row stride of 4.
  const std::vector<float> w = {1, 2, 3, 99, -1, 0, 1, 99}, b = {0.5f, -10.f},
                           x = {1, 1, 2, 3, 0, 1};
  const k::Dense d{w.data(), b.data(), 2, 3, 4};
  std::vector<float> y(4);
  k::dense_reference(y.data(), x.data(), 3, 2, d, Activation::kNone);
  CHECK(y == std::vector<float>{9.5f, -9.f, 6.5f, -12.f});
  k::dense_reference(y.data(), x.data(), 3, 2, d, Activation::kRelu);
  CHECK(y == std::vector<float>{9.5f, 0.f, 6.5f, 0.f});
}

TEST_CASE("linear matches dense_reference, with and without bias, and accumulates") {
  const auto [rows, out, in] =
      GENERATE(table<int, int, int>({{1, 1, 1}, {300, 70, 45}, {512, 64, 10}, {129, 128, 128}}));
  for (const bool bias : {true, false}) {
    const Layer layer(out, in, 3u, bias);
    const auto x = k::test::random_values(u(rows) * u(in), 4u);
    const auto want = reference(x, in, rows, layer.view, Activation::kNone);
    std::vector<float> y(u(rows) * u(out), kUntouched);
    k::linear(y.data(), out, x.data(), in, rows, layer.view, false);
    INFO("rows " << rows << ", " << out << " x " << in << ", bias " << bias);
    check_close(y, want);
    // accumulate: y0 + x W^T + b.
    const auto y0 = k::test::random_values(y.size(), 5u);
    std::vector<float> acc = y0, want_acc(y0.size());
    k::linear(acc.data(), out, x.data(), in, rows, layer.view, true);
    for (std::size_t e = 0; e < acc.size(); ++e) want_acc[e] = y0[e] + want[e];
    check_close(acc, want_acc);
  }
}

// Every Layer above carries weight_t, so in a libxsmm build the tests run libxsmm's product; this
// one also runs Eigen's (the same Dense without weight_t) beside it: both match the reference,
// with strided x and y, column slices (rows of W^T) and both beta (= and +=), and agree closely.
// Shapes of the network's products, the split geometry parts (K = 10 and 3) among them, and
// odd widths (72, 24 over 17, 12 over 5).
TEST_CASE("the libxsmm product (weight_t) and Eigen's both match, strided and sliced") {
  INFO("product " << k::product_library());
  CHECK(std::string(k::product_library()) == (k::product_uses_weight_t() ? "libxsmm" : "eigen"));
  const auto [rows, out, in, first] = GENERATE(table<int, int, int, int>({{1, 3, 7, 0},
                                                                          {128, 64, 144, 0},
                                                                          {512, 128, 10, 0},
                                                                          {510, 64, 128, 3},
                                                                          {77, 16, 6, 2},
                                                                          {300, 128, 3, 64},
                                                                          {33, 72, 16, 1},
                                                                          {40, 24, 17, 0},
                                                                          {9, 12, 5, 0}}));
  const int full_in = in + first + 5, ld_x = in + 3, ld_y = out + 7;
  const Layer layer(out, full_in, 23u);
  const k::Dense xs = layer.view.columns(first, in), eig = layer.eigen().columns(first, in);
  CHECK(xs.weight_t == layer.wt.data() + u(first) * u(out));
  CHECK(eig.weight_t == nullptr);
  const auto x = k::test::random_values(u(rows) * u(ld_x), 24u);
  const auto y0 = k::test::random_values(u(rows) * u(ld_y), 25u);
  const auto want = reference(x, ld_x, rows, xs, Activation::kNone);
  INFO("rows " << rows << ", " << out << " x " << in << " of " << full_in << " from " << first);
  for (const bool accumulate : {false, true}) {
    std::vector<float> want_y = y0;
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < out; ++c)
        want_y[u(r) * u(ld_y) + u(c)] =
            (accumulate ? y0[u(r) * u(ld_y) + u(c)] : 0.f) + want[u(r) * u(out) + u(c)];
    std::vector<float> a = y0, b = y0, again = y0;
    k::linear(a.data(), ld_y, x.data(), ld_x, rows, xs, accumulate);
    k::linear(b.data(), ld_y, x.data(), ld_x, rows, eig, accumulate);
    k::linear(again.data(), ld_y, x.data(), ld_x, rows, xs, accumulate);
    INFO("accumulate " << accumulate);
    check_close(a, want_y);  // the padding columns [out, ld_y) are y0 in both
    check_close(b, want_y);
    check_close(a, b, 2e-6);
    CHECK(again == a);
  }
}

TEST_CASE("activate applies ReLU, sigmoid and tanh in place on a strided block") {
  const int rows = 40, cols = 13, ld = 20;
  const auto v = k::test::random_values(u(rows) * u(ld), 6u, 4.f);
  for (const Activation act : kAll) {
    auto y = v;
    k::activate(y.data(), ld, rows, cols, act);
    double worst = 0.0;
    std::size_t outside_changed = 0;
    for (std::size_t e = 0; e < y.size(); ++e) {
      if (static_cast<int>(e % u(ld)) >= cols) {
        outside_changed += y[e] != v[e];
        continue;
      }
      const double x = v[e];
      const double want = act == Activation::kRelu      ? std::max(x, 0.0)
                          : act == Activation::kSigmoid ? 1.0 / (1.0 + std::exp(-x))
                          : act == Activation::kTanh    ? std::tanh(x)
                                                        : x;
      worst = std::max(worst, std::fabs(static_cast<double>(y[e]) - want));
    }
    INFO("activation " << static_cast<int>(act));
    CHECK(worst <= 1e-6);
    CHECK(outside_changed == 0);
  }
}

TEST_CASE("sigmoid_fast, tanh_fast and expm1_nonpositive match their formulas in double") {
  // The gates' activations (kernels/fast_exp.hpp): relative error < 1e-6 on a dense sweep of
  // [-87, 87] (sigmoid's e^-|x| is clamped below -87, where it is < 2e-38 anyway) and on tiny
  // |x|, where tanh(x) ~ x and e^x - 1 ~ x must keep their relative precision.
  double worst_sigmoid = 0, worst_tanh = 0, worst_expm1 = 0;
  auto check = [&](float x) {
    const double xd = x;
    auto d = [](float v) { return static_cast<double>(v); };
    const double s = 1.0 / (1.0 + std::exp(-xd)), t = std::tanh(xd);
    worst_sigmoid = std::max(worst_sigmoid, std::fabs(d(k::sigmoid_fast(x)) - s) / s);
    if (t != 0.0)
      worst_tanh = std::max(worst_tanh, std::fabs(d(k::tanh_fast(x)) - t) / std::fabs(t));
    if (x < 0.f) {
      const double m = std::expm1(xd);
      worst_expm1 = std::max(worst_expm1, std::fabs(d(k::expm1_nonpositive(x)) - m) / std::fabs(m));
    }
  };
  for (int i = -870000; i <= 870000; ++i) check(static_cast<float>(i) * 1e-4f);
  for (float x = 1e-30f; x < 1.f; x *= 1.01f) {
    check(x);
    check(-x);
  }
  INFO("worst relative errors: sigmoid " << worst_sigmoid << ", tanh " << worst_tanh << ", expm1 "
                                         << worst_expm1);
  CHECK(worst_sigmoid < 1e-6);
  CHECK(worst_tanh < 1e-6);
  CHECK(worst_expm1 < 1e-6);
  const float inf = std::numeric_limits<float>::infinity();
  CHECK(k::sigmoid_fast(inf) == 1.f);
  CHECK(k::sigmoid_fast(-inf) <= 2e-38f);
  CHECK(k::sigmoid_fast(0.f) == 0.5f);
  CHECK(k::tanh_fast(inf) == 1.f);
  CHECK(k::tanh_fast(-inf) == -1.f);
  CHECK(k::tanh_fast(0.f) == 0.f);
  CHECK(std::signbit(k::tanh_fast(-0.f)));
  CHECK(k::expm1_nonpositive(0.f) == 0.f);
  CHECK(k::expm1_nonpositive(-1000.f) == -1.f);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  CHECK(std::isnan(k::sigmoid_fast(nan)));
  CHECK(std::isnan(k::tanh_fast(nan)));
  CHECK(std::isnan(k::expm1_nonpositive(nan)));
}

TEST_CASE("dense matches dense_reference for every activation, strided input, output and weight") {
  const int rows = 333, out = 50, in = 37;
  const int ld_x = 41, ld_y = 58, ld_w = 40;
  const auto x = k::test::random_values(u(rows) * u(ld_x), 7u);
  for (const bool bias : {true, false}) {
    const Layer strided(out, in, 8u, bias, ld_w);
    for (const Activation act : kAll) {
      const auto want = reference(x, ld_x, rows, strided.view, act);
      std::vector<float> y(u(rows) * u(ld_y), kUntouched);
      k::dense(y.data() + 3, ld_y, x.data(), ld_x, rows, strided.view, act);
      INFO("activation " << static_cast<int>(act) << ", bias " << bias);
      check_close(columns(y, ld_y, 3, out), want);
      CHECK(columns(y, ld_y, 0, 3) == std::vector<float>(u(rows) * 3, kUntouched));
      CHECK(columns(y, ld_y, 3 + out, ld_y - 3 - out) ==
            std::vector<float>(u(rows) * u(ld_y - 3 - out), kUntouched));
    }
  }
}

TEST_CASE("a product bigger than one chunk (rows * in > kMaxProductFloats) still matches") {
  // Chunks of kMaxProductFloats / in rows: 128 rows for in = 256, 8 rows for in = 4096, one row
  // for in = kMaxProductFloats (the widest weight linear() takes with out = 1).
  const auto [rows, out, in] = GENERATE(table<int, int, int>({{300, 128, 256},
                                                              {1000, 32, 1024},
                                                              {37, 8, 4096},
                                                              {5, 1, k::kMaxProductFloats},
                                                              {2049, 64, 64}}));
  REQUIRE(static_cast<long long>(out) * in <= k::kMaxProductFloats);
  const Layer layer(out, in, 9u);
  const auto x = k::test::random_values(u(rows) * u(in), 10u);
  INFO("rows " << rows << ", " << out << " x " << in);
  for (const Activation act : {Activation::kNone, Activation::kRelu}) {
    const auto want = reference(x, in, rows, layer.view, act);
    std::vector<float> y(want.size(), kUntouched);
    k::dense(y.data(), out, x.data(), in, rows, layer.view, act);
    check_close(y, want);
    std::vector<float> one(want.size()), two(want.size());
    k::dense_parallel(one.data(), out, x.data(), in, rows, layer.view, act, false, 1);
    k::dense_parallel(two.data(), out, x.data(), in, rows, layer.view, act, false, 2);
    check_close(one, want);
    CHECK(two == one);
  }
}

TEST_CASE("linear refuses a weight larger than kMaxProductFloats") {
  const Layer big(129, 256, 11u);   // 33024 floats
  const Layer edge(128, 256, 12u);  // 32768: allowed
  const auto x = k::test::random_values(u(4) * 256, 13u);
  std::vector<float> y(4 * 129);
  CHECK_THROWS_AS(k::linear(y.data(), 129, x.data(), 256, 4, big.view, false),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::dense(y.data(), 129, x.data(), 256, 4, big.view, Activation::kRelu),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::dense(y.data(), 129, x.data(), 256, 4, big.view, Activation::kNone),
                  std::invalid_argument);
  k::Mlp one_layer;
  one_layer.depth = 1;
  one_layer.layer[0] = big.view;
  CHECK_THROWS_AS(k::mlp(y.data(), 129, x.data(), 256, 4, one_layer, Activation::kRelu, nullptr),
                  std::invalid_argument);
  // One row block: the parallel kernels run it on the calling thread (more blocks: below).
  CHECK_THROWS_AS(
      k::dense_parallel(y.data(), 129, x.data(), 256, 4, big.view, Activation::kNone, false, 2),
      std::invalid_argument);
  CHECK_THROWS_AS(
      k::dense_parallel(y.data(), 129, x.data(), 256, 4, big.view, Activation::kNone, false, 1),
      std::invalid_argument);
  CHECK_NOTHROW(k::linear(y.data(), 128, x.data(), 256, 4, edge.view, false));
  // A column slice is its own, smaller weight (the split first layers rely on this).
  CHECK_NOTHROW(k::linear(y.data(), 129, x.data(), 256, 4, big.view.columns(0, 128), false));
}

// An exception inside a parallel region of two threads reaches the caller (kernels/parallel.hpp);
// it used to leave the OpenMP region and terminate the program.
TEST_CASE(
    "dense_parallel and mlp_parallel throw invalid_argument for an oversized weight at 2 threads",
    "[dense]") {
  const Layer big(129, 256, 11u);
  const int rows = 2 * k::kRowBlock;  // two row blocks: a real parallel region at 2 threads
  const auto x = k::test::random_values(u(rows) * 256, 13u);
  std::vector<float> y(u(rows) * 129);
  CHECK_THROWS_AS(
      k::dense_parallel(y.data(), 129, x.data(), 256, rows, big.view, Activation::kNone, false, 2),
      std::invalid_argument);
  k::Mlp one_layer;
  one_layer.depth = 1;
  one_layer.layer[0] = big.view;
  CHECK_THROWS_AS(
      k::mlp_parallel(y.data(), 129, x.data(), 256, rows, one_layer, Activation::kRelu, nullptr, 2),
      std::invalid_argument);
}

// parallel_region: a team's shares cover every item once, the same count gives a thread the same
// items in every step, a barrier orders the steps, and an exception in a step reaches the caller
// (the first by step, then item) without leaving the team waiting at a later barrier.
TEST_CASE("parallel_region splits steps statically, barriers order them, errors reach the caller",
          "[dense][parallel]") {
  for (const int threads : {1, 2, 3}) {
    INFO("threads " << threads);
    const int count = 10;
    std::vector<int> owner(u(count), -1), again(u(count), -1), sum(u(count), 0);
    k::parallel_region(threads, [&](k::Team& team) {
      CHECK(team.size() == threads);
      team.for_each(count, [&](int i) { owner[u(i)] = team.rank(); });
      team.for_each(count, [&](int i) { again[u(i)] = owner[u(i)]; });  // same items: no barrier
      team.barrier();
      team.for_each(count, [&](int i) {  // reads items other threads wrote
        for (int j = 0; j < count; ++j) sum[u(i)] += owner[u(j)] >= 0 ? 1 : 0;
      });
      team.single(threads - 1, [&] { CHECK(team.rank() == threads - 1); });
    });
    for (int i = 0; i < count; ++i) {
      CHECK(owner[u(i)] >= 0);
      CHECK(again[u(i)] == owner[u(i)]);
      CHECK(sum[u(i)] == count);
      if (i > 0) CHECK(owner[u(i)] >= owner[u(i - 1)]);  // contiguous shares in rank order
    }
    int steps_after = 0;
    try {
      k::parallel_region(threads, [&](k::Team& team) {
        team.for_each(count, [&](int i) {
          if (i == 7 || i == 8) throw std::invalid_argument("item " + std::to_string(i));
        });
        team.barrier();
        team.for_each(count, [&](int) {
#pragma omp atomic
          ++steps_after;
        });
        team.barrier();
      });
      FAIL("no exception");
    } catch (const std::invalid_argument& e) {
      CHECK(std::string(e.what()) == "item 7");
    }
    CHECK(steps_after == 0);  // past the barrier every thread skips the later steps
  }
}

// for_each_claimed: every item runs exactly once, whichever thread claims it, also when items
// wait on a value another thread publishes as it goes (the level-0 groups behind the FPS); a
// failed step stops the waiters instead of leaving them waiting; a team of one refuses to wait
// for a value nothing can publish.
TEST_CASE("for_each_claimed runs each item once, wait_until sees what was published before it",
          "[dense][parallel]") {
  for (const int threads : {1, 2, 3}) {
    INFO("threads " << threads);
    const int count = 200;
    std::vector<int> produced(u(count), 0), runs(u(count), 0), seen(u(count), -1);
    std::atomic<int> published{0}, next{0};
    k::parallel_region(threads, [&](k::Team& team) {
      team.single(0, [&] {
        for (int i = 0; i < count; ++i) {
          produced[u(i)] = 1000 + i;
          if (i % 7 == 6 || i == count - 1) published.store(i + 1, std::memory_order_release);
        }
      });
      team.for_each_claimed(next, count, [&](int i) {
        if (!team.wait_until(published, i + 1)) return;
        ++runs[u(i)];
        seen[u(i)] = produced[u(i)];
      });
    });
    for (int i = 0; i < count; ++i) {
      CHECK(runs[u(i)] == 1);
      CHECK(seen[u(i)] == 1000 + i);
    }
    // The publisher fails: the waiters give up, the error reaches the caller, nothing hangs.
    std::atomic<int> never{0}, next2{0}, waited{0};
    try {
      k::parallel_region(threads, [&](k::Team& team) {
        team.single(0, [&] { throw std::runtime_error("publisher failed"); });
        team.for_each_claimed(next2, count, [&](int) {
          if (team.wait_until(never, 1)) waited.fetch_add(1);
        });
        team.barrier();
      });
      FAIL("no exception");
    } catch (const std::runtime_error& e) {
      CHECK(std::string(e.what()) == "publisher failed");
    }
    CHECK(waited.load() == 0);
  }
  std::atomic<int> nothing{0}, next{0};
  CHECK_THROWS_AS(k::parallel_region(1,
                                     [&](k::Team& team) {
                                       team.for_each_claimed(next, 1, [&](int) {
                                         if (team.wait_until(nothing, 1)) FAIL("waited");
                                       });
                                     }),
                  std::logic_error);
}

TEST_CASE("dense_parallel matches the reference, is thread-count independent, and accumulates") {
  const auto [rows, out, in] = GENERATE(table<int, int, int>(
      {{1, 64, 64}, {127, 64, 144}, {128, 64, 192}, {2049, 128, 42}, {8192, 8, 6}}));
  const Layer layer(out, in, 14u);
  const auto x = k::test::random_values(u(rows) * u(in), 15u);
  const auto y0 = k::test::random_values(u(rows) * u(out), 16u);
  INFO("rows " << rows << ", " << out << " x " << in);
  for (const Activation act : kAll) {
    const auto want = reference(x, in, rows, layer.view, act);
    std::vector<float> first;
    for (const int threads : {1, 2, 3}) {
      std::vector<float> y(want.size(), kUntouched);
      k::dense_parallel(y.data(), out, x.data(), in, rows, layer.view, act, false, threads);
      if (threads == 1) {
        check_close(y, want);
        first = y;
      } else {
        CHECK(y == first);
      }
    }
    // accumulate: act(y0 + x W^T + b).
    const auto lin = reference(x, in, rows, layer.view, Activation::kNone);
    std::vector<float> want_acc(y0.size());
    for (std::size_t e = 0; e < y0.size(); ++e) want_acc[e] = y0[e] + lin[e];
    k::activate(want_acc.data(), out, rows, out, act);
    std::vector<float> acc1 = y0, acc2 = y0;
    k::dense_parallel(acc1.data(), out, x.data(), in, rows, layer.view, act, true, 1);
    k::dense_parallel(acc2.data(), out, x.data(), in, rows, layer.view, act, true, 2);
    check_close(acc1, want_acc);
    CHECK(acc2 == acc1);
  }
}

TEST_CASE("mlp and mlp_parallel match the chained reference, thread-count independent") {
  // Shapes of the network: pyramid level 0 [8, 8, 16] over 6, the coarse set abstraction
  // [128, 64, 64] over 67, a mask [128, 64] over 144, a relay [64] over 67.
  const auto [rows, widths] = GENERATE(table<int, std::vector<int>>({{1, {6, 8, 8, 16}},
                                                                     {255, {6, 8, 8, 16}},
                                                                     {2048, {67, 128, 64, 64}},
                                                                     {777, {144, 128, 64}},
                                                                     {300, {67, 64}}}));
  const Chain chain(widths, 17u);
  const k::Mlp& m = chain.mlp;
  CHECK(m.in() == widths.front());
  CHECK(m.out() == widths.back());
  CHECK(m.max_width() == *std::max_element(widths.begin() + 1, widths.end()));
  const auto x = k::test::random_values(u(rows) * u(m.in()), 18u);
  INFO("rows " << rows << ", depth " << m.depth);
  for (const Activation act : {Activation::kRelu, Activation::kNone}) {
    const auto want = reference(x, rows, m, act);
    std::vector<float> scratch(k::mlp_scratch_floats(m, rows)), serial(want.size(), kUntouched);
    k::mlp(serial.data(), m.out(), x.data(), m.in(), rows, m, act, scratch.data());
    check_close(serial, want);
    std::vector<float> first;
    for (const int threads : {1, 2, 3}) {
      std::vector<float> ws(k::mlp_parallel_scratch_floats(m, threads)), y(want.size(), kUntouched);
      k::mlp_parallel(y.data(), m.out(), x.data(), m.in(), rows, m, act, ws.data(), threads);
      if (threads == 1) {
        check_close(y, want);
        first = y;
      } else {
        CHECK(y == first);
      }
    }
  }
}

// narrow_mlp_max (kernels/narrow_mlp.hpp): the MLP and the max over each group of k rows
// against the chained reference and max_over_neighbours_reference, at the pyramid's shapes and
// at edge cases (k = 1, a group longer than one tile, widths of 24 and 56, depth 1 and 2), a
// strided input and output; refused shapes throw and narrow_mlp_fits says which are taken.
TEST_CASE("narrow_mlp_max matches the MLP then the max over each group") {
  const auto [groups, k_rows, widths] =
      GENERATE(table<int, int, std::vector<int>>({{16, 32, {6, 8, 8, 16}},
                                                  {16, 32, {19, 16, 16, 32}},
                                                  {7, 16, {35, 32, 32, 64}},
                                                  {5, 1, {6, 8, 8, 16}},
                                                  {3, 45, {19, 16, 16, 32}},
                                                  {4, 70, {10, 24, 56}},
                                                  {9, 3, {64, 64}},
                                                  {2, 13, {3, 40, 8, 48}}}));
  const Chain chain(widths, 23u);
  const k::Mlp& m = chain.mlp;
  REQUIRE(k::narrow_mlp_fits(m));
  const int rows = groups * k_rows, ld_x = m.in() + 3, ld_out = m.out() + 5;
  INFO("groups " << groups << ", k " << k_rows << ", depth " << m.depth << ", in " << m.in());
  const auto x = k::test::random_values(u(rows) * u(ld_x), 24u);
  const auto pairs = reference(columns(x, ld_x, 0, m.in()), rows, m, Activation::kRelu);
  std::vector<float> want(u(groups) * u(m.out()));
  k::max_over_neighbours_reference(want.data(), pairs.data(), groups, k_rows, m.out());
  std::vector<float> got(u(groups) * u(ld_out), kUntouched);
  k::narrow_mlp_max(got.data(), ld_out, x.data(), ld_x, groups, k_rows, m);
  check_close(columns(got, ld_out, 0, m.out()), want);
  for (int g = 0; g < groups; ++g)  // the padding of each output row is left alone
    for (int c = m.out(); c < ld_out; ++c) CHECK(got[u(g) * u(ld_out) + u(c)] == kUntouched);
  std::vector<float> again(got.size(), kUntouched);
  k::narrow_mlp_max(again.data(), ld_out, x.data(), ld_x, groups, k_rows, m);
  CHECK(again == got);  // deterministic
  // Without bound W^T (an Eigen build's layers) the kernel transposes W itself: the same result.
  k::Mlp plain = m;
  for (int l = 0; l < plain.depth; ++l) plain.layer[l].weight_t = nullptr;
  std::vector<float> transposed_here(got.size(), kUntouched);
  k::narrow_mlp_max(transposed_here.data(), ld_out, x.data(), ld_x, groups, k_rows, plain);
  CHECK(transposed_here == got);
}

TEST_CASE("narrow_mlp_fits takes the pyramid's narrow levels only") {
  CHECK(k::narrow_mlp_fits(Chain({6, 8, 8, 16}, 1u).mlp));
  CHECK(k::narrow_mlp_fits(Chain({35, 32, 32, 64}, 1u).mlp));
  CHECK_FALSE(k::narrow_mlp_fits(Chain({67, 64, 64, 128}, 1u).mlp));  // pyramid level 3: wide
  CHECK_FALSE(k::narrow_mlp_fits(Chain({67, 128, 64, 64}, 1u).mlp));  // the coarse abstraction
  CHECK_FALSE(k::narrow_mlp_fits(Chain({6, 12, 16}, 1u).mlp));        // not a multiple of 8
  CHECK_FALSE(k::narrow_mlp_fits(Chain({65, 8}, 1u).mlp));            // input too wide
  Chain no_bias({6, 8}, 1u);
  no_bias.mlp.layer[0].bias = nullptr;
  CHECK_FALSE(k::narrow_mlp_fits(no_bias.mlp));
  std::vector<float> x(64 * 65, 0.f), y(64, 0.f);
  CHECK_THROWS_AS(k::narrow_mlp_max(y.data(), 8, x.data(), 6, 1, 1, no_bias.mlp),
                  std::invalid_argument);
  const Chain ok({6, 8}, 1u);
  CHECK_THROWS_AS(k::narrow_mlp_max(y.data(), 8, x.data(), 6, 1, 0, ok.mlp), std::invalid_argument);
}

TEST_CASE("mlp reads a strided input and writes a strided output, depth 1 needs no scratch") {
  const Chain chain({3, 5}, 8u);
  CHECK(k::mlp_scratch_floats(chain.mlp, 100) == 0);
  const auto wide = k::test::random_values(10 * 7, 9u);  // rows of 7, the first 3 used
  std::vector<float> y(10 * 9, kUntouched);
  k::mlp(y.data() + 2, 9, wide.data(), 7, 10, chain.mlp, Activation::kRelu, nullptr);
  check_close(columns(y, 9, 2, 5),
              reference(columns(wide, 7, 0, 3), 10, chain.mlp, Activation::kRelu));
  CHECK(columns(y, 9, 0, 2) == std::vector<float>(20, kUntouched));
  CHECK(columns(y, 9, 7, 2) == std::vector<float>(20, kUntouched));
  const Chain deep({3, 16, 4, 8}, 10u);
  CHECK(k::mlp_scratch_floats(deep.mlp, 100) == 2 * 100 * 16);
  CHECK(k::mlp_parallel_scratch_floats(deep.mlp, 3) ==
        3 * k::mlp_scratch_floats(deep.mlp, k::kRowBlock));
}

TEST_CASE("a split first layer via Dense::columns equals the layer on the concatenation") {
  // The cost-volume embedding's first layer: W [G (10), f (C), g (C)] with C = 16, 128 outputs.
  // Sum of the three column slices (bias on one of them), then ReLU, against dense() and the
  // reference on the concatenated rows.
  const int rows = 1000, C = 16, in = 10 + 2 * C, out = 128;
  const Layer layer(out, in, 19u);
  const auto cat = k::test::random_values(u(rows) * u(in), 20u);
  const auto geo = columns(cat, in, 0, 10), f = columns(cat, in, 10, C),
             g = columns(cat, in, 10 + C, C);
  const auto want = reference(cat, in, rows, layer.view, Activation::kRelu);
  std::vector<float> whole(want.size());
  k::dense(whole.data(), out, cat.data(), in, rows, layer.view, Activation::kRelu);
  check_close(whole, want);

  k::Dense f_cols = layer.view.columns(10, C);
  CHECK(f_cols.out == out);
  CHECK(f_cols.in == C);
  CHECK(f_cols.stride() == in);
  CHECK(f_cols.bias == nullptr);
  f_cols.bias = layer.view.bias;
  std::vector<float> split(want.size(), kUntouched);
  k::linear(split.data(), out, f.data(), C, rows, f_cols, false);
  k::linear(split.data(), out, g.data(), C, rows, layer.view.columns(10 + C, C), true);
  k::linear(split.data(), out, geo.data(), 10, rows, layer.view.columns(0, 10), true);
  k::activate(split.data(), out, rows, out, Activation::kRelu);
  check_close(split, want);
  check_close(split, whole);
  // The same with dense_parallel accumulating the last slice (how the layers combine parts).
  std::vector<float> par(want.size());
  k::dense_parallel(par.data(), out, f.data(), C, rows, f_cols, Activation::kNone, false, 2);
  k::dense_parallel(par.data(), out, g.data(), C, rows, layer.view.columns(10 + C, C),
                    Activation::kNone, true, 2);
  k::dense_parallel(par.data(), out, geo.data(), 10, rows, layer.view.columns(0, 10),
                    Activation::kRelu, true, 2);
  check_close(par, want);
  // A slice read with the reference directly (ld of the full weight).
  std::vector<float> f_only(u(rows) * u(out));
  k::dense_reference(f_only.data(), f.data(), C, rows, layer.view.columns(10, C),
                     Activation::kNone);
  std::vector<float> f_only_kernel(f_only.size());
  k::linear(f_only_kernel.data(), out, f.data(), C, rows, layer.view.columns(10, C), false);
  check_close(f_only_kernel, f_only);
}

TEST_CASE("dense kernels with zero rows write nothing") {
  const Layer layer(8, 4, 21u);
  const Chain chain({4, 8, 8}, 22u);
  std::vector<float> x(4, 1.f), y(8, kUntouched);
  k::linear(y.data(), 8, x.data(), 4, 0, layer.view, false);
  k::dense(y.data(), 8, x.data(), 4, 0, layer.view, Activation::kRelu);
  k::dense_parallel(y.data(), 8, x.data(), 4, 0, layer.view, Activation::kRelu, false, 2);
  std::vector<float> ws(k::mlp_parallel_scratch_floats(chain.mlp, 2));
  k::mlp_parallel(y.data(), 8, x.data(), 4, 0, chain.mlp, Activation::kRelu, ws.data(), 2);
  CHECK(y == std::vector<float>(8, kUntouched));
}

TEST_CASE("dense kernels leave the caller's OpenMP thread count alone") {
  const Chain chain({8, 16}, 3u);
  const auto in = k::test::random_values(8 * 600, 4u);
  std::vector<float> y(16 * 600), ws(k::mlp_parallel_scratch_floats(chain.mlp, 2));
  const int before = omp_get_max_threads();
  for (const int threads : {1, 2}) {
    k::dense_parallel(y.data(), 16, in.data(), 8, 600, chain.mlp.layer[0], Activation::kRelu, false,
                      threads);
    k::mlp_parallel(y.data(), 16, in.data(), 8, 600, chain.mlp, Activation::kRelu, ws.data(),
                    threads);
    CHECK(omp_get_max_threads() == before);
  }
}

TEST_CASE("linear_weight_gradient matches its reference, is thread-count independent") {
  // Rows below, at and past one libxsmm block (256) and one chunk (kGradientChunkRows), narrow
  // and wide inputs (the trainer's first layers take 3-10 channels).
  const auto [rows, out, in] = GENERATE(table<int, int, int>({{1, 8, 3},
                                                              {255, 64, 64},
                                                              {257, 24, 10},
                                                              {k::kGradientChunkRows, 128, 3},
                                                              {k::kGradientChunkRows + 1, 64, 131},
                                                              {9001, 64, 128}}));
  INFO("rows " << rows << ", " << out << " x " << in);
  const auto dy = k::test::random_values(u(rows) * u(out), 31u);
  const auto x = k::test::random_values(u(rows) * u(in), 32u);
  std::vector<float> want(u(out) * u(in));
  k::linear_weight_gradient_reference(want.data(), dy.data(), x.data(), rows, out, in);
  // A sum of `rows` O(1) products: float errs by ~sqrt(rows) * 6e-8 of its terms' scale.
  const double tol = 1e-5 * std::sqrt(static_cast<double>(rows));
  std::vector<float> scratch(k::linear_weight_gradient_scratch_floats(rows, out, in), kUntouched);
  std::vector<float> first;
  for (const int threads : {1, 2, 3}) {
    std::vector<float> dw(want.size(), kUntouched);
    k::linear_weight_gradient(dw.data(), dy.data(), x.data(), rows, out, in, scratch.data(),
                              threads);
    if (threads == 1) {
      check_close(dw, want, tol);
      first = dw;
    } else {
      CHECK(dw == first);
    }
  }
  CHECK(k::linear_weight_gradient_scratch_floats(rows, out, in) ==
        u((rows - 1) / k::kGradientChunkRows) * u(out) * u(in));
}

TEST_CASE("linear_weight_gradient refuses empty shapes") {
  std::vector<float> dw(4), dy(4), x(4);
  CHECK_THROWS_AS(k::linear_weight_gradient(dw.data(), dy.data(), x.data(), 0, 2, 2, nullptr, 1),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::linear_weight_gradient(dw.data(), dy.data(), x.data(), 2, 0, 2, nullptr, 1),
                  std::invalid_argument);
}
