#pragma once
// The DSLO weights bound to the composite layers: views (pointers) into a WeightsFile's values,
// one field per block of the layer graph (docs/layer_graph.md "Tensor naming").
#include <array>

#include "kernels/layers/cost_volume.hpp"
#include "kernels/layers/dense.hpp"
#include "kernels/layers/pose_head.hpp"
#include "kernels/layers/recurrent.hpp"
#include "kernels/layers/set_upconv.hpp"
#include "weights/weights_file.hpp"

namespace dslo::network {

struct NetworkWeights {
  std::array<layers::Mlp, 4> pyramid;                 ///< pyramid.l{0..3}.mlp
  layers::CostVolumeWeights cv_coarse;                ///< cv.coarse (C = 64, at level 2)
  std::array<layers::CostVolumeWeights, 4> cv;        ///< cv.l{0..3}, by level
  layers::Mlp coarse_sa, coarse_mask;                 ///< coarse.sa, coarse.mask
  layers::RelayPathWeights relay_cell, relay_hidden;  ///< relay.cell, relay.hidden
  layers::LstmWeights lstm;                           ///< lstm.*
  std::array<layers::Mlp, 4> mask;                    ///< mask.l{0..3}, by level
  std::array<layers::SetUpconvWeights, 3> up_embedding, up_mask;  ///< up.l{0..2}.{embedding,mask}
  std::array<layers::GruWeights, 3> gru;              ///< gru.l{0..2}
  layers::PoseHeadWeights head_coarse;                ///< head.coarse
  std::array<layers::PoseHeadWeights, 4> head;        ///< head.l{0..3}, by level
};

/// Views into `file` (which must outlive the result). Every tensor is looked up by its canonical
/// name with its expected shape; a mismatch throws dslo::Error (the loader has checked already).
NetworkWeights bind_weights(const weights::WeightsFile& file);

}  // namespace dslo::network
