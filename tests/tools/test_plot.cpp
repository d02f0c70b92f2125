// The SVG trajectory plot: grid steps, and the parts a reader needs (axes in metres, legend,
// start marker, one polyline per series, forward drawn upwards).
#include <string>

#include <catch2/catch.hpp>

#include "common/svg_plot.hpp"

using namespace dslo::tools;

TEST_CASE("grid steps are 1, 2 or 5 times a power of ten", "[tools][plot]") {
  CHECK(nice_step(100, 8) == Approx(20));    // 12.5 -> 20
  CHECK(nice_step(1000, 8) == Approx(200));  // 125 -> 200
  CHECK(nice_step(35, 8) == Approx(5));      // 4.4 -> 5
  CHECK(nice_step(8, 8) == Approx(1));
  CHECK(nice_step(0, 8) == 1.0);
}

TEST_CASE("the SVG holds both trajectories, axes, legend and start", "[tools][plot]") {
  PoseList gt, est;
  for (int i = 0; i < 50; ++i) {
    Pose T = Pose::Identity();
    T(2, 3) = i;  // forward
    gt.push_back(T);
    T(0, 3) = 0.1 * i;  // drifting right
    est.push_back(T);
  }
  const std::string svg =
      trajectory_svg({{"ground truth", "#222222", &gt}, {"estimate <a&b>", "#d62728", &est}}, "t");
  CHECK(svg.rfind("<svg", 0) == 0);
  CHECK(svg.find("</svg>") != std::string::npos);
  CHECK(svg.find("x [m] (right)") != std::string::npos);
  CHECK(svg.find("z [m] (forward)") != std::string::npos);
  CHECK(svg.find(">ground truth<") != std::string::npos);
  CHECK(svg.find("estimate &lt;a&amp;b&gt;") != std::string::npos);  // labels are escaped
  CHECK(svg.find(">start<") != std::string::npos);
  std::size_t polylines = 0;
  for (auto p = svg.find("<polyline"); p != std::string::npos; p = svg.find("<polyline", p + 1)) {
    ++polylines;
  }
  CHECK(polylines == 2);
  // Forward is up: the first ground-truth point (z = 0) is drawn below the last (z = 49).
  const auto pts = svg.find("points=\"", svg.find("#222222\" stroke-width=\"2\"")) + 8;
  const std::string first = svg.substr(pts, svg.find(' ', pts) - pts);
  const double y_first = std::stod(first.substr(first.find(',') + 1));
  const auto end = svg.find("\"/>", pts);
  const auto last_start = svg.rfind(' ', svg.rfind(' ', end) - 1) + 1;
  const std::string last = svg.substr(last_start, svg.rfind(' ', end) - last_start);
  const double y_last = std::stod(last.substr(last.find(',') + 1));
  CHECK(y_first > y_last);
}
