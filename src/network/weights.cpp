#include "network/weights.hpp"

#include <map>
#include <string>
#include <vector>

#include "dslo/error.hpp"

namespace dslo::network {

void check_network_file(const weights::WeightsFile& file) {
  // Check 10: exactly the canonical names, each with its shape. In format version 1 the set does
  // not depend on the config.
  std::map<std::string, std::vector<std::int64_t>> expected;
  for (const LayerSpec& s : layer_specs(file.config)) {
    expected[s.name + ".weight"] = {s.out, s.in};
    expected[s.name + ".bias"] = {s.out};
  }
  for (const auto& [name, shape] : expected) {
    const auto it = file.tensors.find(name);
    if (it == file.tensors.end())
      weights::fail(file.path, "missing tensor '" + name + "' (expected shape " +
                                   weights::shape_string(shape) + ")");
    if (it->second.shape != shape)
      weights::fail(file.path, "tensor '" + name + "' has shape " +
                                   weights::shape_string(it->second.shape) + ", expected " +
                                   weights::shape_string(shape));
  }
  for (const auto& [name, slice] : file.tensors)
    if (!expected.count(name))
      weights::fail(file.path, "unexpected tensor '" + name + "' (not in the layer graph)");
  // Check 11: the config's validity rule and limits.
  try {
    validate_config(file.config);
  } catch (const Error& e) {
    weights::fail(file.path, e.problem());
  }
}

NetworkWeights bind_weights(const weights::WeightsFile& file) {
  NetworkWeights w;
  for_each_layer(w, [&](kernels::Dense& d, const LayerSpec& s) {
    d.weight = file.get(s.name + ".weight", {s.out, s.in});
    d.bias = file.get(s.name + ".bias", {s.out});
  });
  return w;
}

}  // namespace dslo::network
