#pragma once
// The DSLO weights bound to the composite layers: views (pointers) into a WeightsFile's values,
// by the canonical names of the layer graph (network/layer_graph.hpp).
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
NetworkWeights bind_weights(const weights::WeightsFile& file);

}  // namespace dslo::network
