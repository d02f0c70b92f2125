#pragma once
// One frame's cached state (docs/network.md "Point feature pyramid", computed once per frame and
// reused by the two pairs the frame takes part in): the sampled points, the four pyramid levels,
// the neighbour indices of every point set, and the frame's own neighbourhoods that a pair needs
// when the frame is the source (they do not depend on the weights or on the pose). Every buffer is
// sized once from the config (allocate()); building a pyramid allocates nothing.
#include <array>
#include <cstdint>
#include <vector>

#include "dslo/config.hpp"
#include "kernels/ball_query.hpp"
#include "kernels/knn.hpp"
#include "kernels/layers/layout.hpp"

namespace dslo::network {

struct FramePyramid {
  int num_points = 0;                                ///< N
  std::array<int, 4> n{};                            ///< n_l, points of level l
  std::vector<float> points;                         ///< (N, 3) sampled camera-frame points [m]
  std::array<std::vector<std::int32_t>, 4> fps_idx;  ///< (n_l) FPS picks, indices into level l-1
  std::array<std::vector<float>, 4> xyz;             ///< (n_l, 3) level-l points [m]
  std::array<std::vector<std::int32_t>, 4> groups;  ///< (n_l, k_l) grouping, indices into level l-1
  std::array<std::vector<float>, 4> feat;           ///< (n_l, C_l) level-l features F_l

  // The frame's own neighbourhoods, used when it is the source S of a pair (all unwarped).
  std::array<std::vector<std::int32_t>, 4>
      self_nbr;  ///< (n_l, refine k_self) into level l (CV step 2)
  std::vector<std::int32_t>
      coarse_self_nbr;  ///< (n_2, coarse k_self) into level 2 (coarse CV step 2)
  std::array<std::vector<std::int32_t>, 3> up_nbr;  ///< (n_l, upconv_k) into level l+1, l = 0..2
  std::vector<std::int32_t> coarse_sa_groups;  ///< (n_3, coarse_sa_k) into level 2 (decision 12)
  bool has_source_neighbourhoods = false;

  /// Exact kNN over `points` (index 0) and over xyz[l] (index l + 1).
  std::array<kernels::GridKnn, 5> grid;
  /// Ball-query copies of the same sets, bound only for levels whose grouping is "ball".
  std::array<kernels::BallQuery, 5> ball;
  bool valid = false;

  /// Sizes every buffer for `config` (the only allocation).
  void allocate(const ModelConfig& config);
  /// The kNN search over level l (-1 = the sampled points).
  [[nodiscard]] const kernels::GridKnn& knn(int level) const {
    return grid[static_cast<std::size_t>(level + 1)];
  }
  /// Level l's points and features F_l as one view.
  [[nodiscard]] layers::PointSet level(int l) const;
};

}  // namespace dslo::network
