#include "network/frame.hpp"

#include "network/layer_graph.hpp"

namespace dslo::network {

void FramePyramid::allocate(const ModelConfig& config) {
  num_points = config.num_points;
  points.assign(3 * static_cast<std::size_t>(num_points), 0.f);
  grid[0].reserve(num_points);
  ball[0].reserve(num_points);
  for (std::size_t l = 0; l < 4; ++l) {
    const auto nl = static_cast<std::size_t>(config.levels[l].points);
    n[l] = config.levels[l].points;
    fps_idx[l].assign(nl, 0);
    xyz[l].assign(3 * nl, 0.f);
    groups[l].assign(nl * static_cast<std::size_t>(config.levels[l].k), 0);
    feat[l].assign(nl * static_cast<std::size_t>(feature_width(static_cast<int>(l))), 0.f);
    self_nbr[l].assign(nl * static_cast<std::size_t>(config.refine_k_self), 0);
    if (l < 3) up_nbr[l].assign(nl * static_cast<std::size_t>(config.upconv_k), 0);
    grid[l + 1].reserve(config.levels[l].points);
    ball[l + 1].reserve(config.levels[l].points);
  }
  coarse_self_nbr.assign(
      static_cast<std::size_t>(n[2]) * static_cast<std::size_t>(config.coarse_k_self), 0);
  coarse_sa_groups.assign(
      static_cast<std::size_t>(n[3]) * static_cast<std::size_t>(config.coarse_sa_k), 0);
  valid = false;
  has_source_neighbourhoods = false;
}

layers::PointSet FramePyramid::level(int l) const {
  const auto L = static_cast<std::size_t>(l);
  return {xyz[L].data(), feat[L].data(), n[L], feature_width(l)};
}

}  // namespace dslo::network
