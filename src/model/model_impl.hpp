#pragma once
// dslo::ModelImpl: the loaded weights file and the network weights bound to it. Immutable after
// construction, so one instance serves any number of streams and threads.
#include <vector>

#include "network/weights.hpp"
#include "weights/weights_file.hpp"

namespace dslo {

class ModelImpl {
 public:
  explicit ModelImpl(weights::WeightsFile file)
      : file_(checked(std::move(file))), weights_(network::bind_weights(file_, &transposed_)) {}
  ModelImpl(const ModelImpl&) = delete;
  ModelImpl& operator=(const ModelImpl&) = delete;

  [[nodiscard]] const weights::WeightsFile& file() const noexcept { return file_; }
  [[nodiscard]] const network::NetworkWeights& weights() const noexcept { return weights_; }
  [[nodiscard]] const ModelConfig& config() const noexcept { return file_.config; }

 private:
  static weights::WeightsFile checked(weights::WeightsFile file) {
    network::check_network_file(file);
    return file;
  }
  weights::WeightsFile file_;        // owns the float data ...
  std::vector<float> transposed_;    // ... and the product's W^T copies (libxsmm build) ...
  network::NetworkWeights weights_;  // ... these views point into (so the class is not movable)
};

}  // namespace dslo
