#pragma once
// dslo::Model: a loaded, validated, immutable DSLO network. Share one Model between many
// dslo::Odometry streams (and threads): nothing in it changes after load().
#include <memory>
#include <string>

#include "dslo/config.hpp"

namespace dslo {

// The loaded file and its weights bound to the layer graph (src/model/model_impl.hpp).
class ModelImpl;

class Model {
 public:
  /// Reads and validates a weights file (weights_format.md): magic, version, checksum, config,
  /// and every tensor's name, dtype and shape against the layer graph.
  /// Throws dslo::Error naming the file and the first problem found.
  [[nodiscard]] static std::shared_ptr<const Model> load(const std::string& path);

  [[nodiscard]] const ModelConfig& config() const noexcept;
  /// Free-form provenance from the file's metadata (what it was trained on), "" if none.
  [[nodiscard]] const std::string& description() const noexcept;
  [[nodiscard]] const std::string& path() const noexcept;
  [[nodiscard]] const ModelImpl& impl() const noexcept;

  ~Model();
  Model(const Model&) = delete;
  Model& operator=(const Model&) = delete;

 private:
  Model() = default;
  std::unique_ptr<ModelImpl> impl_;
  ModelConfig config_;
  std::string description_;
  std::string path_;
};

}  // namespace dslo
