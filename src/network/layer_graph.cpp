#include "network/layer_graph.hpp"

#include <cmath>
#include <cstdio>
#include <utility>

#include "dslo/error.hpp"
#include "kernels/layers/layout.hpp"

namespace dslo::network {
namespace {

using kernels::sz;
using layers::kGeometryWidth;
using layers::kWidth;

// The walk's vocabulary: a single layer, an MLP NAME [a, b, ...] over `in` inputs (layers
// NAME.0, NAME.1, ...), and the composite blocks, each named as in docs/layer_graph.md.
struct Walker {
  const LayerVisitor& visit;

  void layer(kernels::Dense& d, const std::string& name, int out, int in) const {
    d.out = out;
    d.in = in;
    d.ld = in;
    visit(d, LayerSpec{name, out, in});
  }
  void mlp(kernels::Mlp& m, const std::string& name, int in,
           std::initializer_list<int> widths) const {
    m.depth = 0;
    for (const int out : widths) {
      layer(m.layer[m.depth], name + "." + std::to_string(m.depth), out, in);
      ++m.depth;
      in = out;
    }
  }
  // Attentive cost volume over features of width c (docs/network.md "Attentive cost volume").
  void cost_volume(layers::CostVolumeWeights& w, const std::string& name, int c) const {
    mlp(w.embed, name + ".embed", kGeometryWidth + 2 * c, {128, kWidth, kWidth});
    mlp(w.query_geo, name + ".query_geo", kGeometryWidth, {kWidth});
    mlp(w.query_attn, name + ".query_attn", 2 * kWidth, {128, kWidth});
    mlp(w.self_geo, name + ".self_geo", kGeometryWidth, {kWidth});
    mlp(w.self_attn, name + ".self_attn", 2 * kWidth + c, {128, kWidth});
  }
  void relay(layers::RelayPathWeights& w, const std::string& name) const {
    mlp(w.mlp, name + ".mlp", kWidth + 3, {kWidth});
    layer(w.out, name + ".out", kWidth, kWidth);
  }
  void upconv(layers::SetUpconvWeights& w, const std::string& name, int c) const {
    mlp(w.pair, name + ".pair", kWidth + 3, {128, kWidth});
    mlp(w.point, name + ".point", kWidth + c, {kWidth});
  }
  void head(layers::PoseHeadWeights& w, const std::string& name) const {
    layer(w.hidden, name + ".hidden", 256, kWidth);
    layer(w.rotation, name + ".rotation", 4, 256);
    layer(w.translation, name + ".translation", 3, 256);
  }
};

}  // namespace

void for_each_layer(NetworkWeights& w, const LayerVisitor& visit) {
  const Walker g{visit};
  // Point feature pyramid (docs/network.md "Point feature pyramid"): level 0 groups [x_j - x_c,
  // x_j].
  g.mlp(w.pyramid[0], "pyramid.l0.mlp", 6, {8, 8, feature_width(0)});
  for (int l = 1; l <= 3; ++l) {
    const int c = feature_width(l - 1);
    g.mlp(w.pyramid[sz(l)], "pyramid.l" + std::to_string(l) + ".mlp", 3 + c, {c, c, 2 * c});
  }
  // Cost volumes: the coarse one at level 2, one refinement volume per level.
  g.cost_volume(w.cv_coarse, "cv.coarse", feature_width(2));
  for (int l = 3; l >= 0; --l)
    g.cost_volume(w.cv[sz(l)], "cv.l" + std::to_string(l), feature_width(l));
  // Initial pose (docs/network.md "Initial pose"): set abstraction over [x_j - x_c, CV2_j], mask
  // over [F_3, E_c].
  g.mlp(w.coarse_sa, "coarse.sa", 3 + kWidth, {128, kWidth, kWidth});
  g.mlp(w.coarse_mask, "coarse.mask", feature_width(3) + kWidth, {128, kWidth});
  // Motion information relay and peephole LSTM over [c' (64), E' (64), x = [RE3, F_3]].
  g.relay(w.relay_cell, "relay.cell");
  g.relay(w.relay_hidden, "relay.hidden");
  const int x3 = kWidth + feature_width(3);
  g.layer(w.lstm.forget, "lstm.forget", kWidth, 2 * kWidth + x3);
  g.layer(w.lstm.input, "lstm.input", kWidth, 2 * kWidth + x3);
  g.layer(w.lstm.candidate, "lstm.candidate", kWidth, kWidth + x3);
  g.layer(w.lstm.output, "lstm.output", kWidth, 2 * kWidth + x3);
  g.mlp(w.mask[3], "mask.l3", kWidth + feature_width(3), {128, kWidth});
  // Gated hierarchical refinement, levels 2, 1, 0 (docs/network.md "Levels 2, 1, 0").
  for (int l = 2; l >= 0; --l) {
    const std::string L = std::to_string(l);
    const int c = feature_width(l);
    const auto i = sz(l);
    g.upconv(w.up_embedding[i], "up.l" + L + ".embedding", c);
    g.upconv(w.up_mask[i], "up.l" + L + ".mask", c);
    // GRU over [CE (64), x = [RE_l (64), F_l (C_l)]].
    g.layer(w.gru[i].update, "gru.l" + L + ".update", kWidth, 2 * kWidth + c);
    g.layer(w.gru[i].reset, "gru.l" + L + ".reset", kWidth, 2 * kWidth + c);
    g.layer(w.gru[i].candidate, "gru.l" + L + ".candidate", kWidth, 2 * kWidth + c);
    // Mask over [E_l (64), F_l (C_l), CM (64)]: 128 + C_l inputs.
    g.mlp(w.mask[i], "mask.l" + L, 2 * kWidth + c, {128, kWidth});
  }
  g.head(w.head_coarse, "head.coarse");
  for (const int l : {3, 2, 1, 0}) g.head(w.head[sz(l)], "head.l" + std::to_string(l));
}

std::vector<LayerSpec> layer_specs(const ModelConfig& /*config*/) {
  std::vector<LayerSpec> specs;
  NetworkWeights scratch;
  for_each_layer(scratch, [&](kernels::Dense&, const LayerSpec& spec) { specs.push_back(spec); });
  return specs;
}

void validate_config(const ModelConfig& c) {
  auto bad = [](const std::string& what) { throw Error("config: " + what); };
  auto text = [](float v) {
    char s[32];
    std::snprintf(s, sizeof s, "%g", static_cast<double>(v));
    return std::string(s);
  };
  // The limits first: nothing below may then overflow or allocate without bound.
  if (c.num_points < 1 || c.num_points > kMaxNumPoints)
    bad("num_points = " + std::to_string(c.num_points) + " must be in [1, " +
        std::to_string(kMaxNumPoints) + "]");
  if (c.levels[0].points > kMaxLevel0Points)
    bad("levels[0].points = " + std::to_string(c.levels[0].points) + " exceeds the limit of " +
        std::to_string(kMaxLevel0Points));
  for (const auto& [name, v] :
       {std::pair<const char*, float>{"crop_abs_x", c.crop_abs_x}, {"crop_abs_z", c.crop_abs_z}})
    if (!(v > 0.f && v <= kMaxCropAbs))
      bad(std::string("preprocess.") + name + " = " + text(v) + " must be in (0, " +
          text(kMaxCropAbs) + "] m");
  if (!(std::fabs(c.ground_y_max) <= kMaxGroundYAbs))
    bad("preprocess.ground_y_max = " + text(c.ground_y_max) + " must be in [-" +
        text(kMaxGroundYAbs) + ", " + text(kMaxGroundYAbs) + "] m");
  for (int l = 0; l < 4; ++l) {
    const LevelConfig& level = c.levels[static_cast<std::size_t>(l)];
    if (!(level.radius >= 0.f && level.radius <= kMaxRadius))
      bad("levels[" + std::to_string(l) + "].radius = " + text(level.radius) + " must be in [0, " +
          text(kMaxRadius) + "] m");
  }
  const std::pair<const char*, int> neighbour_counts[] = {{"levels[0].k", c.levels[0].k},
                                                          {"levels[1].k", c.levels[1].k},
                                                          {"levels[2].k", c.levels[2].k},
                                                          {"levels[3].k", c.levels[3].k},
                                                          {"coarse_cv.k_query", c.coarse_k_query},
                                                          {"coarse_cv.k_self", c.coarse_k_self},
                                                          {"refine_cv.k_query", c.refine_k_query},
                                                          {"refine_cv.k_self", c.refine_k_self},
                                                          {"coarse_sa_k", c.coarse_sa_k},
                                                          {"upconv_k", c.upconv_k},
                                                          {"relay_k", c.relay_k}};
  for (const auto& [name, k] : neighbour_counts)
    if (k > kMaxNeighbours)
      bad(std::string(name) + " = " + std::to_string(k) + " exceeds the limit of " +
          std::to_string(kMaxNeighbours));

  // The validity rule.
  if (c.levels[3].points < 1) bad("levels[3].points must be >= 1");
  int set_size = c.num_points;  // points of level l-1 (level -1 = num_points)
  for (int l = 0; l < 4; ++l) {
    const LevelConfig& level = c.levels[static_cast<std::size_t>(l)];
    const std::string name = "levels[" + std::to_string(l) + "]";
    if (level.points > set_size)
      bad(name + ".points = " + std::to_string(level.points) + " exceeds the " +
          std::to_string(set_size) + " points of the level below");
    if (level.k < 1 || level.k > set_size)
      bad(name + ".k = " + std::to_string(level.k) + " must be in [1, " + std::to_string(set_size) +
          "]");
    if (level.grouping == Grouping::kBall && !(level.radius > 0.f))
      bad(name + ".radius must be > 0 for ball grouping");
    set_size = level.points;
  }
  auto check_k = [&](const char* name, int k, int searched) {
    if (k < 1 || k > searched)
      bad(std::string(name) + " = " + std::to_string(k) + " must be in [1, " +
          std::to_string(searched) + "] (the size of the set it searches)");
  };
  const int n2 = c.levels[2].points, n3 = c.levels[3].points;
  check_k("coarse_cv.k_query", c.coarse_k_query, n2);  // searches R_2
  check_k("coarse_cv.k_self", c.coarse_k_self, n2);    // searches S_2
  check_k("refine_cv.k_query", c.refine_k_query,
          n3);  // searches R_l at every level; level 3 is the smallest
  check_k("refine_cv.k_self", c.refine_k_self, n3);
  check_k("coarse_sa_k", c.coarse_sa_k, n2);  // groups level 2 around level-3 centroids
  check_k("upconv_k", c.upconv_k, n3);        // searches level l+1; level 3 is the smallest
  check_k("relay_k", c.relay_k, n3);
}

}  // namespace dslo::network
