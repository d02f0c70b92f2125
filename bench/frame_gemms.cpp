#include "frame_gemms.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "dslo/error.hpp"
#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"
#include "network/layer_graph.hpp"

namespace dslo::bench {
namespace {

using kernels::Dense;
using kernels::kRowBlock;
using kernels::Mlp;
using layers::kGeometryWidth;
using layers::kWidth;
using layers::queries_per_block;

// The network's layer table: every Dense with its out/in and canonical name, no weights bound.
struct LayerTable {
  network::NetworkWeights w;
  std::map<const Dense*, std::string> names;
  LayerTable() {
    network::for_each_layer(
        w, [&](Dense& d, const network::LayerSpec& spec) { names[&d] = spec.name; });
  }
  [[nodiscard]] const std::string& name(const Dense& d) const { return names.at(&d); }
};

// Lists the products of the composite layers, mirroring kernels/layers/*.cpp call by call.
class Lister {
 public:
  Lister(const LayerTable& table, std::vector<Gemm>& out, bool split)
      : t_(table), out_(out), split_(split) {}
  Stage stage = Stage::kPyramid;

  // Columns [col0, col0 + in) of `d` (in < 0: the whole layer) over `rows` rows, cut into
  // products of `block_rows` rows.
  void product(const Dense& d, std::int64_t rows, std::int64_t block_rows, bool parallel,
               const char* part = "", int col0 = 0, int in = -1, bool accumulate = false) {
    if (rows <= 0) return;
    Gemm g;
    g.layer = t_.name(d);
    g.part = part;
    g.stage = stage;
    g.rows = rows;
    g.in = in < 0 ? d.in : in;
    g.out = d.out;
    g.col0 = col0;
    g.layer_in = d.in;
    g.block_rows = static_cast<int>(std::min(block_rows, rows));
    g.parallel = parallel;
    g.accumulate = accumulate;
    out_.push_back(g);
  }
  // layers::set_abstraction: blocks of queries_per_block(k) centroids, the MLP serially on their
  // count * k pair rows, the blocks in one parallel region.
  void set_abstraction(const Mlp& m, std::int64_t centroids, int k) {
    const std::int64_t block = std::int64_t{queries_per_block(k)} * k;
    for (int i = 0; i < m.depth; ++i) product(m.layer[i], centroids * k, block, true);
  }
  // kernels::mlp_parallel: kRowBlock rows a block.
  void mlp_parallel(const Mlp& m, std::int64_t rows) {
    for (int i = 0; i < m.depth; ++i) product(m.layer[i], rows, kRowBlock, true);
  }
  // layers::cost_volume on n source and m reference points.
  void cost_volume(const layers::CostVolumeWeights& w, std::int64_t n, std::int64_t m, int k_query,
                   int k_self) {
    const int c = w.c();
    const Dense& e0 = w.embed.layer[0];
    const std::int64_t pq = n * k_query, bq = std::int64_t{queries_per_block(k_query)} * k_query;
    if (split_) {
      product(e0, n, kRowBlock, true, "f", kGeometryWidth, c);      // W_f f_i, per source point
      product(e0, m, kRowBlock, true, "g", kGeometryWidth + c, c);  // W_g g_j + b, per reference
      product(e0, pq, bq, true, "geo", 0, kGeometryWidth, true);    // += W_G G_ij, per pair
    } else {
      product(e0, pq, bq, true);
    }
    for (int i = 1; i < w.embed.depth; ++i) product(w.embed.layer[i], pq, bq, true);
    for (int i = 0; i < w.query_geo.depth; ++i) product(w.query_geo.layer[i], pq, bq, true);
    for (int i = 0; i < w.query_attn.depth; ++i) product(w.query_attn.layer[i], pq, bq, true);
    const Dense& s0 = w.self_attn.layer[0];
    const std::int64_t ps = n * k_self, bs = std::int64_t{queries_per_block(k_self)} * k_self;
    if (split_) {
      product(s0, n, kRowBlock, true, "f", kWidth, c);           // W_f f_i + b, per point
      product(s0, n, kRowBlock, true, "e", kWidth + c, kWidth);  // W_e e_k, per point
    }
    for (int i = 0; i < w.self_geo.depth; ++i) product(w.self_geo.layer[i], ps, bs, true);
    if (split_)
      product(s0, ps, bs, true, "geo", 0, kWidth, true);  // += W_geo geo_ik, per pair
    else
      product(s0, ps, bs, true);
    for (int i = 1; i < w.self_attn.depth; ++i) product(w.self_attn.layer[i], ps, bs, true);
  }
  // layers::set_upconv from m coarse onto n fine points with k neighbours.
  void set_upconv(const layers::SetUpconvWeights& w, std::int64_t n, std::int64_t m, int k) {
    const Dense& p0 = w.pair.layer[0];
    const int per_block = queries_per_block(k);
    const std::int64_t pairs = n * k, block = std::int64_t{per_block} * k;
    if (split_) {
      product(p0, m, kRowBlock, true, "h", 0, kWidth);          // W_h h_k + b, per coarse point
      product(p0, pairs, block, true, "xyz", kWidth, 3, true);  // += W_x (x_k - x_i), per pair
    } else {
      product(p0, pairs, block, true);
    }
    for (int i = 1; i < w.pair.depth; ++i) product(w.pair.layer[i], pairs, block, true);
    for (int i = 0; i < w.point.depth; ++i) product(w.point.layer[i], n, per_block, true);
  }
  // layers::pose_head: one serial row.
  void pose_head(const layers::PoseHeadWeights& w) {
    product(w.hidden, 1, 1, false);
    product(w.rotation, 1, 1, false);
    product(w.translation, 1, 1, false);
  }
  // layers::relay_learned: serial over every pair row.
  void relay(const layers::RelayPathWeights& w, std::int64_t pairs) {
    for (int i = 0; i < w.mlp.depth; ++i) product(w.mlp.layer[i], pairs, pairs, false);
    product(w.out, pairs, pairs, false);
  }

 private:
  const LayerTable& t_;
  std::vector<Gemm>& out_;
  bool split_;
};

}  // namespace

const char* stage_name(Stage stage) {
  switch (stage) {
    case Stage::kPyramid:
      return "pyramid";
    case Stage::kCoarse:
      return "coarse";
    case Stage::kLevel3:
      return "level3";
    case Stage::kLevel2:
      return "level2";
    case Stage::kLevel1:
      return "level1";
    case Stage::kLevel0:
      return "level0";
  }
  return "?";
}

namespace {

// The products of one view of the stream (the scans as given).
std::vector<Gemm> view_gemms(const ModelConfig& c, const OdometryOptions& options, FrameKind kind,
                             bool split) {
  static const LayerTable table;  // the widths do not depend on the config
  const network::NetworkWeights& w = table.w;
  std::vector<Gemm> gemms;
  Lister list(table, gemms, split);
  auto points = [&](int l) { return std::int64_t{c.levels[static_cast<std::size_t>(l)].points}; };

  // network::build_pyramid: the new frame's pyramid every push; without reuse the reference's
  // again (odometry.cpp).
  list.stage = Stage::kPyramid;
  const int pyramids = kind != FrameKind::kFirstFrame && !options.reuse_pyramid ? 2 : 1;
  for (int p = 0; p < pyramids; ++p)
    for (int l = 0; l < 4; ++l)
      list.set_abstraction(w.pyramid[static_cast<std::size_t>(l)], points(l),
                           c.levels[static_cast<std::size_t>(l)].k);
  if (kind == FrameKind::kFirstFrame) return gemms;

  // network::run_pair. The coarse estimate ("Initial pose"): CV2 at level 2, the set abstraction
  // onto level 3, its mask, the coarse head.
  if (kind == FrameKind::kFirstPair || !options.sequential_init) {
    list.stage = Stage::kCoarse;
    list.cost_volume(w.cv_coarse, points(2), points(2), c.coarse_k_query, c.coarse_k_self);
    list.set_abstraction(w.coarse_sa, points(3), c.coarse_sa_k);
    list.mlp_parallel(w.coarse_mask, points(3));
    list.pose_head(w.head_coarse);
  }
  // Level 3: CV, the learned relay of the previous pair's (c, E) (steady state only), the LSTM
  // gates (dense_parallel, one product each), mask, head.
  list.stage = Stage::kLevel3;
  list.cost_volume(w.cv[3], points(3), points(3), c.refine_k_query, c.refine_k_self);
  if (kind == FrameKind::kSteady && options.temporal && options.relay == RelayMode::kLearned) {
    list.relay(w.relay_cell, points(3) * c.relay_k);
    list.relay(w.relay_hidden, points(3) * c.relay_k);
  }
  for (const Dense* gate : {&w.lstm.forget, &w.lstm.input, &w.lstm.candidate, &w.lstm.output})
    list.product(*gate, points(3), kRowBlock, true);
  list.mlp_parallel(w.mask[3], points(3));
  list.pose_head(w.head[3]);
  // Levels 2, 1, 0: CV, the two set upconvs from level l+1, the GRU gates, mask, head.
  for (const int l : {2, 1, 0}) {
    const auto L = static_cast<std::size_t>(l);
    list.stage = l == 2 ? Stage::kLevel2 : l == 1 ? Stage::kLevel1 : Stage::kLevel0;
    list.cost_volume(w.cv[L], points(l), points(l), c.refine_k_query, c.refine_k_self);
    list.set_upconv(w.up_embedding[L], points(l), points(l + 1), c.upconv_k);
    list.set_upconv(w.up_mask[L], points(l), points(l + 1), c.upconv_k);
    for (const Dense* gate : {&w.gru[L].update, &w.gru[L].reset, &w.gru[L].candidate})
      list.product(*gate, points(l), kRowBlock, true);
    list.mlp_parallel(w.mask[L], points(l));
    list.pose_head(w.head[L]);
  }
  return gemms;
}

}  // namespace

std::vector<Gemm> frame_gemms(const ModelConfig& c, const OdometryOptions& options, FrameKind kind,
                              bool split) {
  network::validate_config(c);
  std::vector<Gemm> gemms = view_gemms(c, options, kind, split);
  // OdometryOptions::mirror_average: the mirrored view runs every product again.
  if (options.mirror_average) {
    const std::size_t one_view = gemms.size();
    for (std::size_t i = 0; i < one_view; ++i) gemms.push_back(gemms[i]);
  }
  return gemms;
}

GemmFlops sum_flops(const std::vector<Gemm>& gemms) {
  double by_stage[6] = {0, 0, 0, 0, 0, 0};  // in the order of Stage
  for (const Gemm& g : gemms) by_stage[static_cast<int>(g.stage)] += g.flops();
  GemmFlops f;
  f.pyramid = by_stage[0];
  f.coarse = by_stage[1];
  f.level3 = by_stage[2];
  f.level2 = by_stage[3];
  f.level1 = by_stage[4];
  f.level0 = by_stage[5];
  return f;
}

ModelConfig scaled_config(const ModelConfig& base, int num_points) {
  ModelConfig c = base;
  c.num_points = num_points;
  const double factor = static_cast<double>(num_points) / static_cast<double>(base.num_points);
  std::string sizes;
  for (std::size_t l = 0; l < 4; ++l) {
    const double scaled = std::round(static_cast<double>(base.levels[l].points) * factor);
    c.levels[l].points = static_cast<int>(std::clamp(scaled, 1.0, 1e9));
    sizes += (l ? "/" : "") + std::to_string(c.levels[l].points);
  }
  try {
    network::validate_config(c);
  } catch (const Error& e) {
    throw Error("N = " + std::to_string(num_points) + ": the model's config (N = " +
                std::to_string(base.num_points) + ") scaled to levels " + sizes +
                " (every k unchanged) is one the engine refuses: " + e.problem());
  }
  return c;
}

}  // namespace dslo::bench
