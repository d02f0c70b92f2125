#pragma once
// A hand-written top-down SVG of trajectories: the x-z plane of the camera-0 frame
// (x right, z forward, so "up" on the page is forward), equal scale on both axes, axes in metres,
// a grid at round steps, a legend and a start marker.
#include <string>
#include <vector>

#include "pose_io.hpp"

namespace dslo::tools {

struct PlotSeries {
  std::string label;
  std::string color;  ///< any SVG colour, e.g. "#1f77b4"
  const PoseList* poses = nullptr;
};

/// The SVG document as a string (testable without a file).
std::string trajectory_svg(const std::vector<PlotSeries>& series, const std::string& title);

/// Writes trajectory_svg() to `path`; throws dslo::Error naming the file on failure.
void write_trajectory_svg(const std::string& path, const std::vector<PlotSeries>& series,
                          const std::string& title);

/// A "nice" grid step (1, 2 or 5 times a power of ten) giving about `target_ticks` over `span`.
double nice_step(double span, int target_ticks);

}  // namespace dslo::tools
