// Latency statistics and progress formatting. (The FLOP count is dslo_bench's, tested in
// test_frame_gemms.cpp.)
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "common/progress.hpp"
#include "common/stats.hpp"

using namespace dslo::tools;

TEST_CASE("quantiles interpolate like numpy", "[tools][stats]") {
  const std::vector<double> v = {5, 1, 4, 2, 3};  // sorted: 1 2 3 4 5
  CHECK(quantile(v, 0.5) == Approx(3));
  CHECK(quantile(v, 0.9) == Approx(4.6));  // position 0.9 * 4 = 3.6
  CHECK(quantile(v, 0.0) == Approx(1));
  CHECK(quantile(v, 1.0) == Approx(5));
  CHECK(quantile({}, 0.5) == 0);
  const auto s = latency_stats(v);
  CHECK(s.count == 5);
  CHECK(s.mean == Approx(3));
  CHECK(s.p95 == Approx(4.8));
  CHECK(s.max == 5);
}

TEST_CASE("progress lines carry frame, rate, ETA and latency", "[tools][progress]") {
  CHECK(format_duration(59.6) == "1:00");
  CHECK(format_duration(3725) == "1:02:05");
  CHECK(format_duration(-1) == "--:--");
  const std::string bar = format_progress(25, 100, 5.0, 81.25, 10);
  CHECK(bar == "[##........] 25/100  5.0 frames/s  ETA 0:15  last 81.2 ms");
  CHECK(format_progress(100, 100, 5.0, 80.0, 0) == "100/100  5.0 frames/s  ETA 0:00  last 80.0 ms");
}
