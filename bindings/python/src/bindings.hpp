#pragma once
// The parts of the Python module dslo._dslo (bindings/python/README.md), one function a part.
#include <nanobind/nanobind.h>

#include <string>

namespace dslo::python {

/// ValueError and TypeError with a message built as a std::string.
[[noreturn]] inline void value_error(const std::string& what) {
  throw nanobind::value_error(what.c_str());
}
[[noreturn]] inline void type_error(const std::string& what) {
  throw nanobind::type_error(what.c_str());
}

/// Model, OdometryOptions (with RefineOptions), Odometry, FrameResult and their enums.
void bind_odometry(nanobind::module_& m);
/// The selection kernels on numpy arrays: fps, knn, ball_query.
void bind_selection(nanobind::module_& m);
/// The trainer's kernels: batchnorm_relu_forward / _backward, batchnorm_relu_max_forward /
/// _backward.
void bind_training(nanobind::module_& m);

}  // namespace dslo::python
