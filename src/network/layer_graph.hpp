#pragma once
// The tensors of the DSLO layer graph (docs/layer_graph.md "Tensor naming", weights_format.md
// "Tensors"): every layer name with its [out, in] shape. The list is the single place the
// engine's expectations about a weights file are written down; the loader checks a file against
// it and the network binds its weights by these names.
#include <string>
#include <vector>

#include "dslo/config.hpp"

namespace dslo::network {

/// Feature width C_l of pyramid level l (0..3): 16, 32, 64, 128.
constexpr int feature_width(int level) { return 16 << level; }

/// One layer: tensors `<name>.weight` (out, in) and `<name>.bias` (out).
struct LayerSpec {
  std::string name;
  int out = 0, in = 0;
};

/// Every layer of the graph, in a fixed order. The set does not depend on the config (channel
/// widths are fixed by the design), but the config is taken so that it could.
std::vector<LayerSpec> layer_specs(const ModelConfig& config);

/// Throws dslo::Error ("config: ...") when the config breaks the validity rule of
/// docs/layer_graph.md ("Model config").
void validate_config(const ModelConfig& config);

}  // namespace dslo::network
