// The trainer's kernels (kernels/batchnorm.hpp: BatchNorm + ReLU, and its fused max over k; the
// dense layers' product, kernels/dense.hpp) on CPU float32 arrays of any DLPack framework (torch
// tensors pass without a copy), for python/dslo_train/fast.py. The caller allocates every output;
// nothing is returned. The GIL is released while they run.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "kernels/batchnorm.hpp"
#include "kernels/dense.hpp"
#include "kernels/types.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace dslo::python {
namespace {

using In = nb::ndarray<const float, nb::c_contig, nb::device::cpu>;
using Out = nb::ndarray<float, nb::c_contig, nb::device::cpu>;
using IndexIn = nb::ndarray<const kernels::Index, nb::c_contig, nb::device::cpu>;
using IndexOut = nb::ndarray<kernels::Index, nb::c_contig, nb::device::cpu>;

/// `a` must be (m, c); the error names the kernel and the array.
template <typename Array>
void check_rows(const char* name, const Array& a, int m, int c,
                const char* kernel = "batchnorm_relu") {
  if (a.ndim() != 2 || a.shape(0) != static_cast<std::size_t>(m) ||
      a.shape(1) != static_cast<std::size_t>(c))
    value_error(std::string(kernel) + ": " + name + " must be (" + std::to_string(m) + ", " +
                std::to_string(c) + ")");
}

/// `a` must be (c,).
template <typename Array>
void check_vec(const char* name, const Array& a, int c, const char* kernel = "batchnorm_relu") {
  if (a.ndim() != 1 || a.shape(0) != static_cast<std::size_t>(c))
    value_error(std::string(kernel) + ": " + name + " must be (" + std::to_string(c) + ",)");
}

/// The per-channel arrays both backwards take, each (c,).
void check_backward_vectors(const In& mean, const In& invstd, const In& weight, const In& bias,
                            const Out& dweight, const Out& dbias, int c) {
  check_vec("mean", mean, c);
  check_vec("invstd", invstd, c);
  check_vec("weight", weight, c);
  check_vec("bias", bias, c);
  check_vec("dweight", dweight, c);
  check_vec("dbias", dbias, c);
}

std::pair<int, int> rows_of(const In& x) {
  if (x.ndim() != 2 || x.shape(0) < 1 || x.shape(1) < 1 || x.shape(0) >= (std::size_t{1} << 31) ||
      x.shape(1) >= (std::size_t{1} << 20))
    value_error("batchnorm_relu: x must be a non-empty (m, c) float32 array");
  return {static_cast<int>(x.shape(0)), static_cast<int>(x.shape(1))};
}

void forward(const In& x, const In& weight, const In& bias, float eps, Out y, Out mean, Out var,
             Out invstd, int num_threads) {
  const auto [m, c] = rows_of(x);
  check_vec("weight", weight, c);
  check_vec("bias", bias, c);
  check_rows("y", y, m, c);
  check_vec("mean", mean, c);
  check_vec("var", var, c);
  check_vec("invstd", invstd, c);
  if (!(eps > 0.f)) value_error("batchnorm_relu: eps must be > 0");
  std::vector<float> scratch(kernels::batchnorm_scratch_floats(m, c));
  nb::gil_scoped_release release;
  kernels::batchnorm_relu_forward(y.data(), mean.data(), var.data(), invstd.data(), x.data(),
                                  weight.data(), bias.data(), m, c, eps, scratch.data(),
                                  num_threads);
}

void backward(const In& dy, const In& x, const In& mean, const In& invstd, const In& weight,
              const In& bias, Out dx, Out dweight, Out dbias, int num_threads) {
  const auto [m, c] = rows_of(x);
  check_rows("dy", dy, m, c);
  check_rows("dx", dx, m, c);
  check_backward_vectors(mean, invstd, weight, bias, dweight, dbias, c);
  std::vector<float> scratch(kernels::batchnorm_scratch_floats(m, c));
  nb::gil_scoped_release release;
  kernels::batchnorm_relu_backward(dx.data(), dweight.data(), dbias.data(), dy.data(), x.data(),
                                   mean.data(), invstd.data(), weight.data(), bias.data(), m, c,
                                   scratch.data(), num_threads);
}

/// x (groups, k, c): -> {groups, k, c}.
std::array<int, 3> groups_of(const In& x) {
  if (x.ndim() != 3 || x.shape(0) < 1 || x.shape(1) < 1 || x.shape(2) < 1 ||
      x.shape(2) >= (std::size_t{1} << 20) || x.shape(0) * x.shape(1) >= (std::size_t{1} << 31))
    value_error("batchnorm_relu_max: x must be a non-empty (groups, k, c) float32 array");
  return {static_cast<int>(x.shape(0)), static_cast<int>(x.shape(1)), static_cast<int>(x.shape(2))};
}


void max_forward(const In& x, const In& weight, const In& bias, float eps, Out out, IndexOut arg,
                 Out mean, Out var, Out invstd, int num_threads) {
  const auto [groups, k, c] = groups_of(x);
  check_vec("weight", weight, c);
  check_vec("bias", bias, c);
  check_rows("out", out, groups, c, "batchnorm_relu_max");
  check_rows("arg", arg, groups, c, "batchnorm_relu_max");
  check_vec("mean", mean, c);
  check_vec("var", var, c);
  check_vec("invstd", invstd, c);
  if (!(eps > 0.f)) value_error("batchnorm_relu_max: eps must be > 0");
  std::vector<float> scratch(kernels::batchnorm_scratch_floats(groups * k, c));
  nb::gil_scoped_release release;
  kernels::batchnorm_relu_max_forward(out.data(), arg.data(), mean.data(), var.data(),
                                      invstd.data(), x.data(), weight.data(), bias.data(), groups,
                                      k, c, eps, scratch.data(), num_threads);
}

void max_backward(const In& dout, const IndexIn& arg, const In& x, const In& mean, const In& invstd,
                  const In& weight, const In& bias, Out dx, Out dweight, Out dbias,
                  int num_threads) {
  const auto [groups, k, c] = groups_of(x);
  check_rows("dout", dout, groups, c, "batchnorm_relu_max");
  check_rows("arg", arg, groups, c, "batchnorm_relu_max");
  check_backward_vectors(mean, invstd, weight, bias, dweight, dbias, c);
  if (dx.ndim() != 3 || dx.shape(0) != x.shape(0) || dx.shape(1) != x.shape(1) ||
      dx.shape(2) != x.shape(2))
    value_error("batchnorm_relu_max: dx must have x's shape");
  // An arg outside [0, k) would read outside the group: checked here, the kernel trusts it.
  const kernels::Index* a = arg.data();
  for (std::size_t i = 0, n = arg.size(); i < n; ++i)
    if (a[i] < 0 || a[i] >= k) value_error("batchnorm_relu_max: arg holds a row outside [0, k)");
  std::vector<float> scratch(kernels::batchnorm_scratch_floats(groups * k, c));
  nb::gil_scoped_release release;
  kernels::batchnorm_relu_max_backward(
      dx.data(), dweight.data(), dbias.data(), dout.data(), arg.data(), x.data(), mean.data(),
      invstd.data(), weight.data(), bias.data(), groups, k, c, scratch.data(), num_threads);
}

/// y (m, out) = x (m, in) W^T (+ b), or y += that when `accumulate`: the engine's product
/// (kernels::dense_parallel: libxsmm where the library was built with it, its fixed row blocks).
/// weight (out, in) and weight_t (in, out) hold the same values (the libxsmm operand is W^T).
void linear(const In& x, const In& weight, const In& weight_t, std::optional<In> bias, Out y,
            bool accumulate, int num_threads) {
  if (x.ndim() != 2 || x.shape(0) < 1 || x.shape(1) < 1 || x.shape(0) >= (std::size_t{1} << 31))
    value_error("linear: x must be a non-empty (m, in) float32 array");
  if (weight.ndim() != 2 || weight.shape(1) != x.shape(1))
    value_error("linear: weight must be (out, " + std::to_string(x.shape(1)) + ")");
  const int m = static_cast<int>(x.shape(0)), in = static_cast<int>(x.shape(1));
  const int out = static_cast<int>(weight.shape(0));
  if (static_cast<long long>(out) * in > kernels::kMaxProductFloats)
    value_error("linear: a " + std::to_string(out) + " x " + std::to_string(in) +
                " weight exceeds the kernel's " + std::to_string(kernels::kMaxProductFloats) +
                " floats");
  check_rows("weight_t", weight_t, in, out, "linear");
  if (bias) check_vec("bias", *bias, out, "linear");
  check_rows("y", y, m, out, "linear");
  const kernels::Dense w{weight.data(), bias ? bias->data() : nullptr, out, in, 0, weight_t.data()};
  nb::gil_scoped_release release;
  kernels::dense_parallel(y.data(), out, x.data(), in, m, w, kernels::Activation::kNone,
                          accumulate, num_threads);
}

/// dw (out, in) = dy (m, out)^T x (m, in): the weight gradient of linear()
/// (kernels::linear_weight_gradient: libxsmm where the library was built with it, fixed chunks).
void linear_weight_gradient(const In& dy, const In& x, Out dw, int num_threads) {
  if (x.ndim() != 2 || x.shape(0) < 1 || x.shape(1) < 1 || x.shape(0) >= (std::size_t{1} << 31) ||
      x.shape(1) >= (std::size_t{1} << 20))
    value_error("linear_weight_gradient: x must be a non-empty (m, in) float32 array");
  const int m = static_cast<int>(x.shape(0)), in = static_cast<int>(x.shape(1));
  if (dy.ndim() != 2 || dy.shape(0) != x.shape(0) || dy.shape(1) < 1 ||
      dy.shape(1) >= (std::size_t{1} << 20))
    value_error("linear_weight_gradient: dy must be (" + std::to_string(m) + ", out), out >= 1");
  const int out = static_cast<int>(dy.shape(1));
  check_rows("dw", dw, out, in, "linear_weight_gradient");
  std::vector<float> scratch(kernels::linear_weight_gradient_scratch_floats(m, out, in));
  nb::gil_scoped_release release;
  kernels::linear_weight_gradient(dw.data(), dy.data(), x.data(), m, out, in, scratch.data(),
                                  num_threads);
}

}  // namespace

void bind_training(nb::module_& m) {
  m.def("linear", &linear, "x"_a, "weight"_a, "weight_t"_a, "bias"_a.none(), "y"_a, nb::kw_only(),
        "accumulate"_a = false, "num_threads"_a = 0,
        "y (m, out) = x (m, in) weight^T (+ bias), or y += that with accumulate: the engine's "
        "dense product; weight_t (in, out) is weight transposed (contiguous)");
  m.def("linear_weight_gradient", &linear_weight_gradient, "dy"_a, "x"_a, "dw"_a, nb::kw_only(),
        "num_threads"_a = 0,
        "dw (out, in) = dy (m, out)^T x (m, in): the weight gradient of linear (fixed chunks of "
        "rows added in order: the same result for any num_threads)");
  m.def("batchnorm_relu_forward", &forward, "x"_a, "weight"_a, "bias"_a, "eps"_a, "y"_a, "mean"_a,
        "var"_a, "invstd"_a, nb::kw_only(), "num_threads"_a = 0,
        "BatchNorm with batch statistics, then ReLU, over the rows of x (m, c): writes y (m, c) "
        "and the per-channel mean, biased var and invstd (c)");
  m.def("batchnorm_relu_backward", &backward, "dy"_a, "x"_a, "mean"_a, "invstd"_a, "weight"_a,
        "bias"_a, "dx"_a, "dweight"_a, "dbias"_a, nb::kw_only(), "num_threads"_a = 0,
        "The gradients of batchnorm_relu_forward (given its x, mean, invstd, weight and bias): "
        "dx (m, c), dweight and dbias (c)");
  m.def("batchnorm_relu_max_forward", &max_forward, "x"_a, "weight"_a, "bias"_a, "eps"_a, "out"_a,
        "arg"_a, "mean"_a, "var"_a, "invstd"_a, nb::kw_only(), "num_threads"_a = 0,
        "BatchNorm (statistics over all groups * k rows of x (groups, k, c)), ReLU, then the "
        "maximum over each group's k rows without writing them: out (groups, c), arg (groups, c) "
        "int32 the first row of the maximum, and the per-channel mean, biased var and invstd");
  m.def("batchnorm_relu_max_backward", &max_backward, "dout"_a, "arg"_a, "x"_a, "mean"_a,
        "invstd"_a, "weight"_a, "bias"_a, "dx"_a, "dweight"_a, "dbias"_a, nb::kw_only(),
        "num_threads"_a = 0,
        "The gradients of batchnorm_relu_max_forward: dx (groups, k, c), dweight and dbias (c)");
}

}  // namespace dslo::python
