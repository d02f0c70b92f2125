#pragma once
// Latency statistics for the tools' summaries and the benchmark.
#include <vector>

namespace dslo::tools {

/// The q-quantile (q in [0, 1]) with linear interpolation between order statistics
/// (numpy's default); 0 for an empty sample.
double quantile(std::vector<double> values, double q);

struct LatencyStats {
  std::size_t count = 0;
  double mean = 0, p50 = 0, p90 = 0, p95 = 0, p99 = 0, max = 0;  ///< same unit as the input
};
LatencyStats latency_stats(const std::vector<double>& values);

}  // namespace dslo::tools
