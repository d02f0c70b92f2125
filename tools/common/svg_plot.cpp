#include "svg_plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>

#include "dslo/error.hpp"

namespace dslo::tools {

double nice_step(double span, int target_ticks) {
  if (!(span > 0) || target_ticks < 1) return 1.0;
  const double raw = span / target_ticks;
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0}) {
    if (m * decade >= raw) return m * decade;
  }
  return 10.0 * decade;
}

namespace {

std::string escape_xml(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '&':
        out += "&amp;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

std::string tick_label(double v, double step) {
  char buf[32];
  const int decimals = step >= 1.0 ? 0 : static_cast<int>(std::ceil(-std::log10(step)));
  std::snprintf(buf, sizeof buf, "%.*f", decimals, std::abs(v) < 1e-9 ? 0.0 : v);
  return buf;
}

}  // namespace

std::string trajectory_svg(const std::vector<PlotSeries>& series, const std::string& title) {
  // Data bounds in metres over every series (x right, z forward).
  double x_min = std::numeric_limits<double>::infinity(), x_max = -x_min;
  double z_min = x_min, z_max = -x_min;
  for (const auto& s : series) {
    if (s.poses == nullptr) continue;
    for (const auto& T : *s.poses) {
      x_min = std::min(x_min, T(0, 3));
      x_max = std::max(x_max, T(0, 3));
      z_min = std::min(z_min, T(2, 3));
      z_max = std::max(z_max, T(2, 3));
    }
  }
  if (!std::isfinite(x_min)) x_min = x_max = z_min = z_max = 0;
  // Square-ish view with 5 % padding and at least 10 m across, equal scale on both axes.
  const double span = std::max({x_max - x_min, z_max - z_min, 10.0}) * 1.1;
  const double x_mid = 0.5 * (x_min + x_max), z_mid = 0.5 * (z_min + z_max);
  const double vx0 = x_mid - span / 2, vz0 = z_mid - span / 2;

  constexpr double kPlot = 640;  // plot area side [px]
  constexpr double kLeft = 70, kTop = 50, kRight = 30, kBottom = 60;
  const double width = kLeft + kPlot + kRight, height = kTop + kPlot + kBottom;
  const double px_per_m = kPlot / span;
  auto sx = [&](double x) { return kLeft + (x - vx0) * px_per_m; };
  auto sy = [&](double z) { return kTop + kPlot - (z - vz0) * px_per_m; };  // forward is up

  std::ostringstream svg;
  svg << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << width << "\" height=\"" << height
      << "\" viewBox=\"0 0 " << width << ' ' << height << "\" font-family=\"sans-serif\">\n";
  svg << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  svg << "<text x=\"" << width / 2 << "\" y=\"28\" text-anchor=\"middle\" font-size=\"16\">"
      << escape_xml(title) << "</text>\n";

  // Grid and tick labels at a round step.
  const double step = nice_step(span, 8);
  svg << "<g stroke=\"#dddddd\" stroke-width=\"1\">\n";
  for (double x = std::ceil(vx0 / step) * step; x <= vx0 + span; x += step) {
    svg << "<line x1=\"" << fmt(sx(x)) << "\" y1=\"" << kTop << "\" x2=\"" << fmt(sx(x))
        << "\" y2=\"" << kTop + kPlot << "\"/>\n";
  }
  for (double z = std::ceil(vz0 / step) * step; z <= vz0 + span; z += step) {
    svg << "<line x1=\"" << kLeft << "\" y1=\"" << fmt(sy(z)) << "\" x2=\"" << kLeft + kPlot
        << "\" y2=\"" << fmt(sy(z)) << "\"/>\n";
  }
  svg << "</g>\n<g font-size=\"12\" fill=\"#333333\">\n";
  for (double x = std::ceil(vx0 / step) * step; x <= vx0 + span; x += step) {
    svg << "<text x=\"" << fmt(sx(x)) << "\" y=\"" << kTop + kPlot + 18
        << "\" text-anchor=\"middle\">" << tick_label(x, step) << "</text>\n";
  }
  for (double z = std::ceil(vz0 / step) * step; z <= vz0 + span; z += step) {
    svg << "<text x=\"" << kLeft - 8 << "\" y=\"" << fmt(sy(z) + 4) << "\" text-anchor=\"end\">"
        << tick_label(z, step) << "</text>\n";
  }
  svg << "</g>\n";
  svg << "<rect x=\"" << kLeft << "\" y=\"" << kTop << "\" width=\"" << kPlot << "\" height=\""
      << kPlot << "\" fill=\"none\" stroke=\"#333333\"/>\n";
  svg << "<text x=\"" << kLeft + kPlot / 2 << "\" y=\"" << height - 18
      << "\" text-anchor=\"middle\" font-size=\"14\">x [m] (right)</text>\n";
  svg << "<text transform=\"translate(20," << kTop + kPlot / 2
      << ") rotate(-90)\" text-anchor=\"middle\" font-size=\"14\">z [m] (forward)</text>\n";

  // Trajectories.
  for (const auto& s : series) {
    if (s.poses == nullptr || s.poses->empty()) continue;
    svg << "<polyline fill=\"none\" stroke=\"" << escape_xml(s.color)
        << "\" stroke-width=\"2\" stroke-linejoin=\"round\" points=\"";
    for (const auto& T : *s.poses) svg << fmt(sx(T(0, 3))) << ',' << fmt(sy(T(2, 3))) << ' ';
    svg << "\"/>\n";
  }
  // Start marker (all series start at the same pose in odometry, so one marker).
  for (const auto& s : series) {
    if (s.poses == nullptr || s.poses->empty()) continue;
    const Pose& T0 = s.poses->front();
    svg << "<circle cx=\"" << fmt(sx(T0(0, 3))) << "\" cy=\"" << fmt(sy(T0(2, 3)))
        << "\" r=\"6\" fill=\"#2ca02c\" stroke=\"black\"/>\n";
    break;
  }

  // Legend, top-left inside the plot.
  const double lx = kLeft + 12, ly = kTop + 12;
  const double lh = 20.0 * static_cast<double>(series.size() + 1) + 8;
  svg << "<rect x=\"" << lx << "\" y=\"" << ly << "\" width=\"190\" height=\"" << lh
      << "\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999999\"/>\n";
  double y = ly + 20;
  for (const auto& s : series) {
    svg << "<line x1=\"" << lx + 10 << "\" y1=\"" << y - 4 << "\" x2=\"" << lx + 40 << "\" y2=\""
        << y - 4 << "\" stroke=\"" << escape_xml(s.color) << "\" stroke-width=\"3\"/>\n";
    svg << "<text x=\"" << lx + 48 << "\" y=\"" << y << "\" font-size=\"13\">"
        << escape_xml(s.label) << "</text>\n";
    y += 20;
  }
  svg << "<circle cx=\"" << lx + 25 << "\" cy=\"" << y - 4
      << "\" r=\"6\" fill=\"#2ca02c\" stroke=\"black\"/>\n";
  svg << "<text x=\"" << lx + 48 << "\" y=\"" << y << "\" font-size=\"13\">start</text>\n";
  svg << "</svg>\n";
  return svg.str();
}

void write_trajectory_svg(const std::string& path, const std::vector<PlotSeries>& series,
                          const std::string& title) {
  std::ofstream out(path);
  if (!out) throw Error(path + ": cannot open for writing");
  out << trajectory_svg(series, title);
  if (!out) throw Error(path + ": write error");
}

}  // namespace dslo::tools
