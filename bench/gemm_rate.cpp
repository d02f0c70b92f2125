#include "gemm_rate.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <tuple>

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

// A product's weight as the engine binds it: the layer's (out, layer_in) W and its W^T (the
// engine's product reads W^T: libxsmm's, in a libxsmm build, not Eigen's), viewed as columns
// [col0, col0 + in), as Dense::columns() gives a split first layer. Built in place (the view
// points into the vectors), so neither copied nor moved.
struct LayerWeights {
  std::vector<float> w, wt;
  kernels::Dense view;
  explicit LayerWeights(const Gemm& g)
      : w(static_cast<std::size_t>(g.out) * static_cast<std::size_t>(g.layer_in)), wt(w.size()) {
    fill(w, 0.7f);
    const auto out = static_cast<std::size_t>(g.out),
               layer_in = static_cast<std::size_t>(g.layer_in);
    for (std::size_t o = 0; o < out; ++o)
      for (std::size_t i = 0; i < layer_in; ++i) wt[i * out + o] = w[o * layer_in + i];
    view = kernels::Dense{w.data(), nullptr, g.out, g.layer_in, g.layer_in, wt.data()}.columns(
        g.col0, g.in);
  }
  LayerWeights(const LayerWeights&) = delete;
  LayerWeights& operator=(const LayerWeights&) = delete;
};

}  // namespace

GemmTimer::GemmTimer(int num_threads, int warmup, int reps)
    : threads_(num_threads), warmup_(warmup), reps_(std::max(1, reps)) {}

double GemmTimer::shape_ms(const Gemm& g) {
  const Key key{g.rows, g.in, g.out, g.block_rows, g.layer_in, g.parallel, g.accumulate};
  if (const auto it = median_ms_.find(key); it != median_ms_.end()) return it->second;
  const auto t_start = Clock::now();
  const auto rows = static_cast<std::size_t>(g.rows);
  std::vector<float> x(rows * static_cast<std::size_t>(g.in));
  std::vector<float> y(rows * static_cast<std::size_t>(g.out), 0.f);
  fill(x, 0.1f);
  const LayerWeights layer(g);
  const kernels::Dense& weight = layer.view;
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

double GemmTimer::region_ms(const std::vector<Gemm>& gemms) {
  const auto t_start = Clock::now();
  // One weight per distinct (out, layer_in, col0, in), made once (std::map keeps the views
  // valid); each product's view looked up here, outside the timed runs.
  std::map<std::tuple<int, int, int, int>, LayerWeights> weights;
  std::vector<const kernels::Dense*> views;
  views.reserve(gemms.size());
  std::size_t x_floats = 1, y_floats = 1;
  for (const Gemm& g : gemms) {
    const auto block = static_cast<std::size_t>(std::max(1, g.block_rows));
    x_floats = std::max(x_floats, block * static_cast<std::size_t>(g.in));
    y_floats = std::max(y_floats, block * static_cast<std::size_t>(g.out));
    views.push_back(&weights.try_emplace(std::make_tuple(g.out, g.layer_in, g.col0, g.in), g)
                         .first->second.view);
  }
  const int team_size = kernels::resolve_threads(threads_);
  std::vector<std::vector<float>> xs(static_cast<std::size_t>(team_size)),
      ys(static_cast<std::size_t>(team_size));
  for (int t = 0; t < team_size; ++t) {
    xs[static_cast<std::size_t>(t)].resize(x_floats);
    fill(xs[static_cast<std::size_t>(t)], 0.1f + 0.01f * static_cast<float>(t));
    ys[static_cast<std::size_t>(t)].assign(y_floats, 0.f);
  }
  auto run = [&] {
    kernels::parallel_region(threads_, [&](kernels::Team& team) {
      const auto rank = static_cast<std::size_t>(team.rank());
      float* x = xs[rank].data();
      float* y = ys[rank].data();
      for (std::size_t p = 0; p < gemms.size(); ++p) {
        const Gemm& g = gemms[p];
        const kernels::Dense& w = *views[p];
        const int block = std::max(1, g.block_rows);
        const int blocks = static_cast<int>((g.rows + block - 1) / block);
        auto body = [&](int b) {
          const int n =
              static_cast<int>(std::min<std::int64_t>(block, g.rows - std::int64_t{b} * block));
          kernels::linear(y, g.out, x, g.in, n, w, g.accumulate);
        };
        if (g.parallel)
          team.for_each(blocks, body);
        else
          team.single(0, [&] {
            for (int b = 0; b < blocks; ++b) body(b);
          });
      }
    });
  };
  for (int i = 0; i < warmup_; ++i) run();
  std::vector<double> times;
  times.reserve(static_cast<std::size_t>(reps_));
  for (int i = 0; i < reps_; ++i) {
    for (auto& y : ys) std::fill(y.begin(), y.end(), 0.f);  // keep the sums bounded
    const auto t0 = Clock::now();
    run();
    times.push_back(ms_since(t0));
  }
  spent_ms_ += ms_since(t_start);
  return tools::quantile(times, 0.5);
}

double GemmTimer::frame_ms(const std::vector<Gemm>& gemms) {
  double ms = 0;
  for (const Gemm& g : gemms) ms += shape_ms(g);
  return ms;
}

}  // namespace dslo::bench
