#include "network/weights.hpp"

#include <map>
#include <string>
#include <vector>

#include "dslo/error.hpp"
#include "kernels/dense.hpp"
#include "kernels/types.hpp"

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

NetworkWeights bind_weights(const weights::WeightsFile& file, std::vector<float>* transposed) {
  NetworkWeights w;
  std::vector<kernels::Dense*> layers;
  std::size_t floats = 0;
  for_each_layer(w, [&](kernels::Dense& d, const LayerSpec& s) {
    d.weight = file.get(s.name + ".weight", {s.out, s.in});
    d.bias = file.get(s.name + ".bias", {s.out});
    layers.push_back(&d);
    floats += kernels::sz(s.out) * kernels::sz(s.in);
  });
  if (transposed == nullptr || !kernels::product_uses_weight_t()) return w;
  // W (out, in) row-major -> W^T (in, out) row-major, one block a layer, in the walk's order.
  transposed->assign(floats, 0.f);
  float* at = transposed->data();
  for (kernels::Dense* d : layers) {
    const std::size_t out = kernels::sz(d->out), in = kernels::sz(d->in);
    for (std::size_t o = 0; o < out; ++o)
      for (std::size_t i = 0; i < in; ++i) at[i * out + o] = d->weight[o * in + i];
    d->weight_t = at;
    at += out * in;
  }
  return w;
}

}  // namespace dslo::network
