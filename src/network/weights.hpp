#pragma once
// The DSLO weights bound to the composite layers: views (pointers) into a WeightsFile's values,
// by the canonical names of the layer graph (network/layer_graph.hpp).
#include <vector>

#include "network/layer_graph.hpp"
#include "weights/weights_file.hpp"

namespace dslo::network {

/// Checks that `file` is a DSLO network: exactly the tensors of the layer graph, each with its
/// shape (weights_format.md check 10), and a config that keeps the validity rule and the limits
/// (check 11).
/// Throws dslo::Error naming the file and the first problem.
void check_network_file(const weights::WeightsFile& file);

/// Views into `file` (which must outlive the result), every tensor looked up by its canonical
/// name with its expected shape (a mismatch throws dslo::Error). Call check_network_file() first
/// for the complete check.
/// With `transposed` and a product that reads them (kernels::product_uses_weight_t(): the
/// libxsmm build), also every layer's W^T, made once here into `*transposed` (resized; it must
/// outlive the result and not be resized again), as each Dense's weight_t.
NetworkWeights bind_weights(const weights::WeightsFile& file,
                            std::vector<float>* transposed = nullptr);

}  // namespace dslo::network
