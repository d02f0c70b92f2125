#include "network/weights.hpp"

#include <string>

#include "network/layer_graph.hpp"

namespace dslo::network {
namespace {

struct Binder {
  const weights::WeightsFile& file;

  layers::Dense dense(const std::string& name, int out, int in) const {
    return layers::Dense{file.get(name + ".weight", {out, in}), file.get(name + ".bias", {out}), out, in, in};
  }
  layers::Mlp mlp(const std::string& name, int in, std::initializer_list<int> widths) const {
    layers::Mlp m;
    for (int out : widths) {
      m.layer[m.depth] = dense(name + "." + std::to_string(m.depth), out, in);
      ++m.depth;
      in = out;
    }
    return m;
  }
  layers::CostVolumeWeights cost_volume(const std::string& name, int c) const {
    layers::CostVolumeWeights w;
    w.embed = mlp(name + ".embed", 10 + 2 * c, {128, 64, 64});
    w.query_geo = mlp(name + ".query_geo", 10, {64});
    w.query_attn = mlp(name + ".query_attn", 128, {128, 64});
    w.self_geo = mlp(name + ".self_geo", 10, {64});
    w.self_attn = mlp(name + ".self_attn", 128 + c, {128, 64});
    w.c = c;
    return w;
  }
  layers::PoseHeadWeights head(const std::string& name) const {
    return {dense(name + ".hidden", 256, 64), dense(name + ".rotation", 4, 256), dense(name + ".translation", 3, 256)};
  }
  layers::SetUpconvWeights upconv(const std::string& name, int c) const {
    return {mlp(name + ".pair", 67, {128, 64}), mlp(name + ".point", 64 + c, {64})};
  }
};

}  // namespace

NetworkWeights bind_weights(const weights::WeightsFile& file) {
  const Binder b{file};
  NetworkWeights w;
  w.pyramid[0] = b.mlp("pyramid.l0.mlp", 6, {8, 8, 16});
  for (int l = 1; l < 4; ++l) {
    const int c = feature_width(l - 1);
    w.pyramid[static_cast<std::size_t>(l)] = b.mlp("pyramid.l" + std::to_string(l) + ".mlp", 3 + c, {c, c, 2 * c});
  }
  w.cv_coarse = b.cost_volume("cv.coarse", 64);
  for (int l = 0; l < 4; ++l)
    w.cv[static_cast<std::size_t>(l)] = b.cost_volume("cv.l" + std::to_string(l), feature_width(l));
  w.coarse_sa = b.mlp("coarse.sa", 67, {128, 64, 64});
  w.coarse_mask = b.mlp("coarse.mask", 192, {128, 64});
  w.relay_cell = {b.mlp("relay.cell.mlp", 67, {64}), b.dense("relay.cell.out", 64, 64)};
  w.relay_hidden = {b.mlp("relay.hidden.mlp", 67, {64}), b.dense("relay.hidden.out", 64, 64)};
  w.lstm = {b.dense("lstm.forget", 64, 320), b.dense("lstm.input", 64, 320), b.dense("lstm.candidate", 64, 256),
            b.dense("lstm.output", 64, 320)};
  w.mask[3] = b.mlp("mask.l3", 192, {128, 64});
  for (int l = 0; l < 3; ++l) {
    const std::string L = "l" + std::to_string(l);
    const int c = feature_width(l);
    const auto i = static_cast<std::size_t>(l);
    w.up_embedding[i] = b.upconv("up." + L + ".embedding", c);
    w.up_mask[i] = b.upconv("up." + L + ".mask", c);
    w.gru[i] = {b.dense("gru." + L + ".update", 64, 128 + c), b.dense("gru." + L + ".reset", 64, 128 + c),
                b.dense("gru." + L + ".candidate", 64, 128 + c)};
    w.mask[i] = b.mlp("mask." + L, 128 + c, {128, 64});
  }
  w.head_coarse = b.head("head.coarse");
  for (int l = 0; l < 4; ++l) w.head[static_cast<std::size_t>(l)] = b.head("head.l" + std::to_string(l));
  return w;
}

}  // namespace dslo::network
