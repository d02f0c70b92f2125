#pragma once
// The machine's GEMM rate at a frame's own product shapes (issue 15: the bound of dslo_bench).
//
// Every distinct shape of frame_gemms() (rows, in, out, rows per product, serial or parallel,
// = or +=) is run the way the engine runs it: the rows cut into the same blocks, each block one
// kernels::linear() call (the engine's product, kernels/dense.cpp: libxsmm's in a libxsmm build,
// with the weight's W^T bound as the network binds it, else Eigen's; no bias, no activation),
// the blocks in a kernels::parallel_for() of the same thread count when the engine runs them in
// parallel. The weight is a column slice of a (out, layer_in) matrix where the engine slices a
// split first layer. `warmup` untimed runs, then `reps` timed ones; a shape's time is the median.
// The frame's GEMM time is the sum over its products of their shape's median time; the rate is
// the products' FLOPs over that time. Differences from the engine, all in the rate's favour or
// neutral: each product has a parallel region of its own (the engine runs a composite layer's
// products in one region); its operands stay hot between runs (in the engine some come from a
// gather or an earlier layer, some from memory).
#include <cstddef>
#include <map>
#include <tuple>
#include <vector>

#include "frame_gemms.hpp"

namespace dslo::bench {

class GemmTimer {
 public:
  GemmTimer(int num_threads, int warmup, int reps);

  /// The summed median times [ms] of `gemms`' products, timing each shape not timed before.
  double frame_ms(const std::vector<Gemm>& gemms);
  /// The median time [ms] of all of `gemms`' products run in one parallel region, as the frame
  /// runs its stages (3 regions a frame, not one a product): each product's blocks split over
  /// the team (a serial product on one thread), operands in per-thread block buffers, no
  /// barrier between products. At 2 threads frame_ms() pays a fork and join a product (a
  /// passive-wait wake-up each); this does not, and is the bound at more than one thread.
  double region_ms(const std::vector<Gemm>& gemms);
  /// Distinct shapes timed so far, and the wall time spent timing them [ms].
  [[nodiscard]] std::size_t shapes() const { return median_ms_.size(); }
  [[nodiscard]] double spent_ms() const { return spent_ms_; }

 private:
  using Key = std::tuple<std::int64_t, int, int, int, int, bool, bool>;
  double shape_ms(const Gemm& g);
  int threads_, warmup_, reps_;
  std::map<Key, double> median_ms_;
  double spent_ms_ = 0;
};

}  // namespace dslo::bench
