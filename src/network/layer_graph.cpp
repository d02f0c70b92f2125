#include "network/layer_graph.hpp"

#include "dslo/error.hpp"

namespace dslo::network {
namespace {

// An MLP NAME with widths [a, b, ...] and input width `in` has layers NAME.0, NAME.1, ...
void add_mlp(std::vector<LayerSpec>& specs, const std::string& name, int in, std::initializer_list<int> widths) {
  int i = 0;
  for (int out : widths) {
    specs.push_back({name + "." + std::to_string(i++), out, in});
    in = out;
  }
}

void add_cost_volume(std::vector<LayerSpec>& specs, const std::string& name, int c) {
  add_mlp(specs, name + ".embed", 10 + 2 * c, {128, 64, 64});
  add_mlp(specs, name + ".query_geo", 10, {64});
  add_mlp(specs, name + ".query_attn", 128, {128, 64});
  add_mlp(specs, name + ".self_geo", 10, {64});
  add_mlp(specs, name + ".self_attn", 128 + c, {128, 64});
}

void add_head(std::vector<LayerSpec>& specs, const std::string& name) {
  specs.push_back({name + ".hidden", 256, 64});
  specs.push_back({name + ".rotation", 4, 256});
  specs.push_back({name + ".translation", 3, 256});
}

}  // namespace

std::vector<LayerSpec> layer_specs(const ModelConfig& /*config*/) {
  std::vector<LayerSpec> s;
  // Point feature pyramid (network.md "Point feature pyramid").
  add_mlp(s, "pyramid.l0.mlp", 6, {8, 8, 16});
  for (int l = 1; l <= 3; ++l) {
    const int c = feature_width(l - 1);
    add_mlp(s, "pyramid.l" + std::to_string(l) + ".mlp", 3 + c, {c, c, 2 * c});
  }
  // Cost volumes: the coarse one at level 2, one refinement volume per level.
  add_cost_volume(s, "cv.coarse", 64);
  for (int l = 3; l >= 0; --l) add_cost_volume(s, "cv.l" + std::to_string(l), feature_width(l));
  // Coarse estimate (network.md "Level 3: initial pose").
  add_mlp(s, "coarse.sa", 67, {128, 64, 64});
  add_mlp(s, "coarse.mask", 192, {128, 64});
  // Motion information relay and peephole LSTM.
  for (const char* path : {"relay.cell", "relay.hidden"}) {
    add_mlp(s, std::string(path) + ".mlp", 67, {64});
    s.push_back({std::string(path) + ".out", 64, 64});
  }
  s.push_back({"lstm.forget", 64, 320});
  s.push_back({"lstm.input", 64, 320});
  s.push_back({"lstm.candidate", 64, 256});
  s.push_back({"lstm.output", 64, 320});
  add_mlp(s, "mask.l3", 192, {128, 64});
  // Gated hierarchical refinement, levels 2, 1, 0.
  for (int l = 2; l >= 0; --l) {
    const std::string L = std::to_string(l);
    const int c = feature_width(l);
    for (const char* path : {"embedding", "mask"}) {
      add_mlp(s, "up.l" + L + "." + path + ".pair", 67, {128, 64});
      add_mlp(s, "up.l" + L + "." + path + ".point", 64 + c, {64});
    }
    for (const char* gate : {"update", "reset", "candidate"}) s.push_back({"gru.l" + L + "." + gate, 64, 128 + c});
    // [E_l (64), F_l (C_l), CM (64)]: 128 + C_l inputs, as dslo_ref builds it (the "in" column
    // of docs/layer_graph.md says 192 + C_l, which contradicts its own list of parts).
    add_mlp(s, "mask.l" + L, 128 + c, {128, 64});
  }
  for (const char* head : {"coarse", "l3", "l2", "l1", "l0"}) add_head(s, std::string("head.") + head);
  return s;
}

void validate_config(const ModelConfig& c) {
  auto bad = [](const std::string& what) { throw Error("config: " + what); };
  if (c.levels[3].points < 1) bad("levels[3].points must be >= 1");
  int set_size = c.num_points;  // points of level l-1 (level -1 = num_points)
  for (int l = 0; l < 4; ++l) {
    const LevelConfig& level = c.levels[static_cast<std::size_t>(l)];
    const std::string name = "levels[" + std::to_string(l) + "]";
    if (level.points > set_size)
      bad(name + ".points = " + std::to_string(level.points) + " exceeds the " + std::to_string(set_size) +
          " points of the level below");
    if (level.k < 1 || level.k > set_size)
      bad(name + ".k = " + std::to_string(level.k) + " must be in [1, " + std::to_string(set_size) + "]");
    if (level.grouping == Grouping::kBall && !(level.radius > 0.f)) bad(name + ".radius must be > 0 for ball grouping");
    set_size = level.points;
  }
  auto check_k = [&](const char* name, int k, int searched) {
    if (k < 1 || k > searched)
      bad(std::string(name) + " = " + std::to_string(k) + " must be in [1, " + std::to_string(searched) +
          "] (the size of the set it searches)");
  };
  const int n2 = c.levels[2].points, n3 = c.levels[3].points;
  check_k("coarse_cv.k_query", c.coarse_k_query, n2);  // searches R_2
  check_k("coarse_cv.k_self", c.coarse_k_self, n2);    // searches S_2
  check_k("refine_cv.k_query", c.refine_k_query, n3);  // searches R_l at every level; level 3 is the smallest
  check_k("refine_cv.k_self", c.refine_k_self, n3);
  check_k("coarse_sa_k", c.coarse_sa_k, n2);           // groups level 2 around level-3 centroids
  check_k("upconv_k", c.upconv_k, n3);                 // searches level l+1; level 3 is the smallest
  check_k("relay_k", c.relay_k, n3);
}

}  // namespace dslo::network
