#pragma once
// The DSLO layer graph (docs/network.md; canonical names in docs/layer_graph.md "Tensor naming",
// weights_format.md "Tensors"), written once: for_each_layer() walks every layer of the network
// in a fixed order with its name and [out, in] shape, and the NetworkWeights field it fills.
// Everything else reads that walk: layer_specs() (what a weights file must hold), bind_weights()
// (network/weights.hpp: views into the file) and Workspace::allocate() (buffer sizes from the
// bound layers' widths).
#include <array>
#include <functional>
#include <string>
#include <vector>

#include "dslo/config.hpp"
#include "kernels/dense.hpp"
#include "kernels/layers/cost_volume.hpp"
#include "kernels/layers/pose_head.hpp"
#include "kernels/layers/recurrent.hpp"
#include "kernels/layers/set_upconv.hpp"

namespace dslo::network {

/// Feature width C_l of pyramid level l (0..3): 16, 32, 64, 128 (docs/network.md "Tensor shapes").
constexpr int feature_width(int level) { return 16 << level; }

/// The network's weights as the composite layers take them, one field per block of the graph.
struct NetworkWeights {
  std::array<kernels::Mlp, 4> pyramid;                ///< pyramid.l{0..3}.mlp
  layers::CostVolumeWeights cv_coarse;                ///< cv.coarse (C = 64, at level 2)
  std::array<layers::CostVolumeWeights, 4> cv;        ///< cv.l{0..3}, by level
  kernels::Mlp coarse_sa, coarse_mask;                ///< coarse.sa, coarse.mask
  layers::RelayPathWeights relay_cell, relay_hidden;  ///< relay.cell, relay.hidden
  layers::LstmWeights lstm;                           ///< lstm.*
  std::array<kernels::Mlp, 4> mask;                   ///< mask.l{0..3}, by level
  std::array<layers::SetUpconvWeights, 3> up_embedding, up_mask;  ///< up.l{0..2}.{embedding,mask}
  std::array<layers::GruWeights, 3> gru;                          ///< gru.l{0..2}
  layers::PoseHeadWeights head_coarse;                            ///< head.coarse
  std::array<layers::PoseHeadWeights, 4> head;                    ///< head.l{0..3}, by level
};

/// One layer: tensors `<name>.weight` (out, in) and `<name>.bias` (out).
struct LayerSpec {
  std::string name;
  int out = 0, in = 0;
};

/// Called once per layer with the field to fill, its canonical name and its shape.
using LayerVisitor = std::function<void(kernels::Dense& field, const LayerSpec& spec)>;

/// Walks every layer of the graph in a fixed order. Sets each Mlp's depth and each Dense's out
/// and in; `visit` fills in the pointers (or only records the spec).
void for_each_layer(NetworkWeights& weights, const LayerVisitor& visit);

/// Every layer of the graph, in the order of for_each_layer(). The set does not depend on the
/// config (channel widths are fixed by the design), but the config is taken so that it could.
std::vector<LayerSpec> layer_specs(const ModelConfig& config);

/// The limits of a config (docs/layer_graph.md "Model config", weights_format.md check 11): 4x
/// the paper's sizes, so that a file cannot make a stream allocate or compute without bound.
constexpr int kMaxNumPoints = 32768;      ///< num_points (the paper: 8192)
constexpr int kMaxLevel0Points = 8192;    ///< levels[0].points (the paper: 2048)
constexpr int kMaxNeighbours = 64;        ///< every k (the paper: at most 32)
constexpr float kMaxRadius = 100.f;       ///< levels[l].radius [m]
constexpr float kMaxCropAbs = 1000.f;     ///< crop_abs_x, crop_abs_z [m]: (0, this]
constexpr float kMaxGroundYAbs = 1000.f;  ///< |ground_y_max| [m]

/// Throws dslo::Error ("config: ...") when the config breaks the validity rule of
/// docs/layer_graph.md ("Model config") or one of the limits above.
void validate_config(const ModelConfig& config);

}  // namespace dslo::network
