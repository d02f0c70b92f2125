#include "gemm_rate.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "common/stats.hpp"
#include "kernels/dense.hpp"
#include "kernels/parallel.hpp"

namespace dslo::bench {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Values of order 1, no zeros or denormals (they would not change the product's speed on this
// path, but keep it honest).
void fill(std::vector<float>& v, float phase) {
  for (std::size_t i = 0; i < v.size(); ++i)
    v[i] = 0.5f + 0.25f * std::sin(phase + 0.37f * static_cast<float>(i % 1024));
}

}  // namespace

GemmTimer::GemmTimer(int num_threads, int warmup, int reps)
    : threads_(num_threads), warmup_(warmup), reps_(std::max(1, reps)) {}

double GemmTimer::shape_ms(const Gemm& g) {
  const Key key{g.rows, g.in, g.out, g.block_rows, g.layer_in, g.parallel, g.accumulate};
  if (const auto it = median_ms_.find(key); it != median_ms_.end()) return it->second;
  const auto t_start = Clock::now();
  const auto rows = static_cast<std::size_t>(g.rows);
  std::vector<float> x(rows * static_cast<std::size_t>(g.in));
  std::vector<float> w(static_cast<std::size_t>(g.out) * static_cast<std::size_t>(g.layer_in));
  std::vector<float> y(rows * static_cast<std::size_t>(g.out), 0.f);
  fill(x, 0.1f);
  fill(w, 0.7f);
  // W^T (layer_in, out), as the network binds it: the engine's product (libxsmm's, in a libxsmm
  // build) runs, not Eigen's.
  std::vector<float> wt(w.size());
  const auto out = static_cast<std::size_t>(g.out), layer_in = static_cast<std::size_t>(g.layer_in);
  for (std::size_t o = 0; o < out; ++o)
    for (std::size_t i = 0; i < layer_in; ++i) wt[i * out + o] = w[o * layer_in + i];
  // Columns [col0, col0 + in) of the layer's (out, layer_in) weight, as Dense::columns() gives.
  const kernels::Dense weight =
      kernels::Dense{w.data(), nullptr, g.out, g.layer_in, g.layer_in, wt.data()}.columns(g.col0,
                                                                                          g.in);
  const int block = std::max(1, g.block_rows);
  const int blocks = static_cast<int>((g.rows + block - 1) / block);
  auto body = [&](int b, int /*thread*/) {
    const std::int64_t r0 = std::int64_t{b} * block;
    const int n = static_cast<int>(std::min<std::int64_t>(block, g.rows - r0));
    kernels::linear(y.data() + static_cast<std::size_t>(r0) * static_cast<std::size_t>(g.out),
                    g.out, x.data() + static_cast<std::size_t>(r0) * static_cast<std::size_t>(g.in),
                    g.in, n, weight, g.accumulate);
  };
  auto run = [&] {
    if (g.parallel) {
      kernels::parallel_for(blocks, threads_, body);
    } else {
      for (int b = 0; b < blocks; ++b) body(b, 0);
    }
  };
  for (int i = 0; i < warmup_; ++i) run();
  std::vector<double> times;
  times.reserve(static_cast<std::size_t>(reps_));
  for (int i = 0; i < reps_; ++i) {
    if (g.accumulate) std::fill(y.begin(), y.end(), 0.f);  // keep the sums bounded
    const auto t0 = Clock::now();
    run();
    times.push_back(ms_since(t0));
  }
  const double median = tools::quantile(times, 0.5);
  median_ms_[key] = median;
  spent_ms_ += ms_since(t_start);
  return median;
}

double GemmTimer::frame_ms(const std::vector<Gemm>& gemms) {
  double ms = 0;
  for (const Gemm& g : gemms) ms += shape_ms(g);
  return ms;
}

}  // namespace dslo::bench
