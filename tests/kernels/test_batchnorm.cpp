// The trainer's BatchNorm + ReLU (kernels/batchnorm.hpp) against its double-precision reference.
//
// Tolerances (error = |got - ref| / (1 + |ref|)): the statistics and y 2e-5 (float partial sums
// over blocks of 1024 rows, one-pass moments around the first row: worst seen ~1e-6); dx 2e-5;
// dweight and dbias, sums over m rows of magnitude up to ~m, relative to (1 + sum |terms|) 1e-5.
// The same bits for 1 and 3 threads (the block order fixes the sums).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "kernels/batchnorm.hpp"

namespace k = dslo::kernels;

namespace {

struct Case {
  int m, c;
  float offset;  // added to every x: a mean far from 0 (the one-pass moments must not cancel)
};

std::vector<float> normal(std::size_t n, std::uint32_t seed, float sd, float mean) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> d(mean, sd);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

double rel(float got, float ref, double scale = 1.0) {
  return std::abs(static_cast<double>(got) - static_cast<double>(ref)) /
         (scale + std::abs(static_cast<double>(ref)));
}

}  // namespace

TEST_CASE("batchnorm_relu forward and backward match the double reference", "[batchnorm]") {
  for (const Case cs : {Case{1, 3, 0.f}, Case{7, 5, 0.f}, Case{1500, 16, 0.f}, Case{5000, 64, 30.f},
                        Case{2049, 128, -4.f}}) {
    const auto n = static_cast<std::size_t>(cs.m) * static_cast<std::size_t>(cs.c);
    const std::vector<float> x = normal(n, 1, 2.f, cs.offset), dy = normal(n, 2, 1.f, 0.f);
    const std::vector<float> weight = normal(static_cast<std::size_t>(cs.c), 3, 0.3f, 1.f);
    const std::vector<float> bias = normal(static_cast<std::size_t>(cs.c), 4, 0.5f, 0.f);
    const auto c = static_cast<std::size_t>(cs.c);
    std::vector<float> y(n), mean(c), var(c), invstd(c), ry(n), rmean(c), rvar(c), rinvstd(c);
    std::vector<float> scratch(k::batchnorm_scratch_floats(cs.m, cs.c));
    k::batchnorm_relu_forward(y.data(), mean.data(), var.data(), invstd.data(), x.data(),
                              weight.data(), bias.data(), cs.m, cs.c, 1e-5f, scratch.data(), 1);
    k::batchnorm_relu_forward_reference(ry.data(), rmean.data(), rvar.data(), rinvstd.data(),
                                        x.data(), weight.data(), bias.data(), cs.m, cs.c, 1e-5f);
    double worst = 0.0;
    for (std::size_t ch = 0; ch < c; ++ch) {
      worst = std::max(
          {worst, rel(mean[ch], rmean[ch]), rel(var[ch], rvar[ch]), rel(invstd[ch], rinvstd[ch])});
    }
    for (std::size_t i = 0; i < n; ++i) worst = std::max(worst, rel(y[i], ry[i]));
    INFO("m " << cs.m << " c " << cs.c << " offset " << cs.offset);
    CHECK(worst < 2e-5);
    // The ReLU clamps: none is negative, and over many rows some are exactly 0.
    CHECK(*std::min_element(y.begin(), y.end()) >= 0.f);
    if (cs.m > 100) CHECK(std::count(y.begin(), y.end(), 0.f) > 0);

    std::vector<float> dx(n), dw(c), db(c), rdx(n), rdw(c), rdb(c);
    k::batchnorm_relu_backward(dx.data(), dw.data(), db.data(), dy.data(), x.data(), mean.data(),
                               invstd.data(), weight.data(), bias.data(), cs.m, cs.c,
                               scratch.data(), 1);
    k::batchnorm_relu_backward_reference(rdx.data(), rdw.data(), rdb.data(), dy.data(), x.data(),
                                         y.data(), mean.data(), invstd.data(), weight.data(), cs.m,
                                         cs.c);
    double worst_dx = 0.0, worst_sum = 0.0;
    for (std::size_t i = 0; i < n; ++i) worst_dx = std::max(worst_dx, rel(dx[i], rdx[i]));
    for (std::size_t ch = 0; ch < c; ++ch) {
      double abs_g = 0.0;  // the scale of the sums: sum of |dy| over the channel
      for (int r = 0; r < cs.m; ++r)
        abs_g += std::abs(static_cast<double>(dy[static_cast<std::size_t>(r) * c + ch]));
      worst_sum = std::max(
          {worst_sum, rel(db[ch], rdb[ch], 1.0 + abs_g), rel(dw[ch], rdw[ch], 1.0 + abs_g)});
    }
    CHECK(worst_dx < 2e-5);
    CHECK(worst_sum < 1e-5);

    // Any thread count: the same bits.
    std::vector<float> y3(n), m3(c), v3(c), i3(c), dx3(n), dw3(c), db3(c);
    k::batchnorm_relu_forward(y3.data(), m3.data(), v3.data(), i3.data(), x.data(), weight.data(),
                              bias.data(), cs.m, cs.c, 1e-5f, scratch.data(), 3);
    k::batchnorm_relu_backward(dx3.data(), dw3.data(), db3.data(), dy.data(), x.data(), m3.data(),
                               i3.data(), weight.data(), bias.data(), cs.m, cs.c, scratch.data(),
                               3);
    CHECK(y3 == y);
    CHECK(m3 == mean);
    CHECK(v3 == var);
    CHECK(dx3 == dx);
    CHECK(dw3 == dw);
    CHECK(db3 == db);
  }
}

TEST_CASE("batchnorm_relu rejects empty shapes", "[batchnorm]") {
  std::vector<float> buf(64);
  CHECK_THROWS_AS(
      k::batchnorm_relu_forward(buf.data(), buf.data(), buf.data(), buf.data(), buf.data(),
                                buf.data(), buf.data(), 0, 4, 1e-5f, buf.data(), 1),
      std::invalid_argument);
  CHECK_THROWS_AS(k::batchnorm_relu_backward(buf.data(), buf.data(), buf.data(), buf.data(),
                                             buf.data(), buf.data(), buf.data(), buf.data(),
                                             buf.data(), 4, 0, buf.data(), 1),
                  std::invalid_argument);
}

TEST_CASE("batchnorm_relu_max is batchnorm_relu, then the first maximum over each group's k rows",
          "[batchnorm]") {
  struct MaxCase {
    int groups, k, c;
    float offset;
  };
  for (const MaxCase cs : {MaxCase{1, 1, 3, 0.f}, MaxCase{5, 4, 7, 0.f}, MaxCase{700, 8, 64, 3.f},
                           MaxCase{300, 32, 16, -2.f}}) {
    const int m = cs.groups * cs.k;
    const auto c = static_cast<std::size_t>(cs.c), kk = static_cast<std::size_t>(cs.k);
    const auto n = static_cast<std::size_t>(m) * c;
    std::vector<float> x = normal(n, 5, 2.f, cs.offset);
    // Exact ties: in every third group, row 2 repeats row 1 (the first of them must win).
    for (std::size_t g = 0; cs.k > 2 && g < static_cast<std::size_t>(cs.groups); g += 3)
      std::copy_n(x.begin() + static_cast<std::ptrdiff_t>((g * kk + 1) * c), c,
                  x.begin() + static_cast<std::ptrdiff_t>((g * kk + 2) * c));
    const std::vector<float> weight = normal(c, 6, 0.5f, 0.2f);  // some scales negative
    const std::vector<float> bias = normal(c, 7, 0.5f, 0.f);
    std::vector<float> scratch(k::batchnorm_scratch_floats(m, cs.c));
    // What it fuses: y of every row, then max over each group's rows, first index on ties.
    std::vector<float> y(n), mean(c), var(c), invstd(c);
    k::batchnorm_relu_forward(y.data(), mean.data(), var.data(), invstd.data(), x.data(),
                              weight.data(), bias.data(), m, cs.c, 1e-5f, scratch.data(), 1);
    const auto groups = static_cast<std::size_t>(cs.groups);
    std::vector<float> want(groups * c);
    std::vector<k::Index> want_arg(groups * c);
    for (std::size_t g = 0; g < groups; ++g)
      for (std::size_t ch = 0; ch < c; ++ch) {
        std::size_t best = 0;
        for (std::size_t j = 1; j < kk; ++j)
          if (y[(g * kk + j) * c + ch] > y[(g * kk + best) * c + ch]) best = j;
        want[g * c + ch] = y[(g * kk + best) * c + ch];
        want_arg[g * c + ch] = static_cast<k::Index>(best);
      }
    std::vector<float> out(groups * c), fmean(c), fvar(c), finvstd(c);
    std::vector<k::Index> arg(groups * c);
    k::batchnorm_relu_max_forward(out.data(), arg.data(), fmean.data(), fvar.data(), finvstd.data(),
                                  x.data(), weight.data(), bias.data(), cs.groups, cs.k, cs.c,
                                  1e-5f, scratch.data(), 1);
    INFO("groups " << cs.groups << " k " << cs.k << " c " << cs.c);
    CHECK(out == want);
    CHECK(arg == want_arg);
    CHECK(fmean == mean);
    CHECK(fvar == var);
    CHECK(finvstd == invstd);

    // The backward: batchnorm_relu_backward of the max's dense gradient (dout at the chosen rows).
    const std::vector<float> dout = normal(groups * c, 8, 1.f, 0.f);
    std::vector<float> dy(n, 0.f);
    for (std::size_t g = 0; g < groups; ++g)
      for (std::size_t ch = 0; ch < c; ++ch)
        dy[(g * kk + static_cast<std::size_t>(want_arg[g * c + ch])) * c + ch] = dout[g * c + ch];
    std::vector<float> dx(n), dw(c), db(c), rdx(n), rdw(c), rdb(c);
    k::batchnorm_relu_backward(rdx.data(), rdw.data(), rdb.data(), dy.data(), x.data(), mean.data(),
                               invstd.data(), weight.data(), bias.data(), m, cs.c, scratch.data(),
                               1);
    k::batchnorm_relu_max_backward(dx.data(), dw.data(), db.data(), dout.data(), arg.data(),
                                   x.data(), mean.data(), invstd.data(), weight.data(), bias.data(),
                                   cs.groups, cs.k, cs.c, scratch.data(), 1);
    double worst_dx = 0.0, worst_sum = 0.0;
    for (std::size_t i = 0; i < n; ++i) worst_dx = std::max(worst_dx, rel(dx[i], rdx[i]));
    for (std::size_t ch = 0; ch < c; ++ch) {
      double abs_g = 0.0;
      for (std::size_t g = 0; g < groups; ++g)
        abs_g += std::abs(static_cast<double>(dout[g * c + ch]));
      worst_sum = std::max(
          {worst_sum, rel(db[ch], rdb[ch], 1.0 + abs_g), rel(dw[ch], rdw[ch], 1.0 + abs_g)});
    }
    CHECK(worst_dx < 2e-5);
    CHECK(worst_sum < 1e-5);

    // Any thread count: the same bits.
    std::vector<float> out3(groups * c), m3(c), v3(c), i3(c), dx3(n), dw3(c), db3(c);
    std::vector<k::Index> arg3(groups * c);
    k::batchnorm_relu_max_forward(out3.data(), arg3.data(), m3.data(), v3.data(), i3.data(),
                                  x.data(), weight.data(), bias.data(), cs.groups, cs.k, cs.c,
                                  1e-5f, scratch.data(), 3);
    k::batchnorm_relu_max_backward(dx3.data(), dw3.data(), db3.data(), dout.data(), arg3.data(),
                                   x.data(), m3.data(), i3.data(), weight.data(), bias.data(),
                                   cs.groups, cs.k, cs.c, scratch.data(), 3);
    CHECK(out3 == out);
    CHECK(arg3 == arg);
    CHECK(dx3 == dx);
    CHECK(dw3 == dw);
    CHECK(db3 == db);
  }
  std::vector<float> buf(64);
  std::vector<k::Index> ibuf(16);
  CHECK_THROWS_AS(k::batchnorm_relu_max_forward(buf.data(), ibuf.data(), buf.data(), buf.data(),
                                                buf.data(), buf.data(), buf.data(), buf.data(), 2,
                                                0, 4, 1e-5f, buf.data(), 1),
                  std::invalid_argument);
}
