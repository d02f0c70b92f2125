#include "dslo/model.hpp"

#include "model/model_impl.hpp"

namespace dslo {

std::shared_ptr<const Model> Model::load(const std::string& path) {
  std::shared_ptr<Model> model(new Model());  // private constructor: no make_shared
  model->impl_ = std::make_unique<ModelImpl>(weights::read_weights_file(path));
  model->config_ = model->impl_->config();
  model->description_ = model->impl_->file().description;
  model->path_ = path;
  return model;
}

Model::~Model() = default;

const ModelConfig& Model::config() const noexcept { return config_; }
const std::string& Model::description() const noexcept { return description_; }
const std::string& Model::path() const noexcept { return path_; }
const ModelImpl& Model::impl() const noexcept { return *impl_; }

}  // namespace dslo
