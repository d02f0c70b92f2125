#include "kernels/layers/dense.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Core>
#include <omp.h>

namespace dslo::layers {
namespace {

using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Stride = Eigen::OuterStride<>;
using MapY = Eigen::Map<RowMajor, Eigen::Unaligned, Stride>;
using MapX = Eigen::Map<const RowMajor, Eigen::Unaligned, Stride>;

inline float sigmoid(float v) { return 1.f / (1.f + std::exp(-v)); }

int thread_count(int num_threads) { return num_threads > 0 ? num_threads : omp_get_max_threads(); }

}  // namespace

int Mlp::max_width() const {
  int w = 0;
  for (int i = 0; i < depth; ++i) w = std::max(w, layer[i].out);
  return w;
}

void linear(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w, bool accumulate) {
  if (rows <= 0) return;
  MapY Y(y, rows, w.out, Stride(ld_y));
  const MapX X(x, rows, w.in, Stride(ld_x));
  const MapX W(w.weight, w.out, w.in, Stride(w.stride()));
  if (accumulate) Y.noalias() += X * W.transpose();
  else Y.noalias() = X * W.transpose();
  if (w.bias != nullptr)
    for (int r = 0; r < rows; ++r) {
      float* row = y + static_cast<std::ptrdiff_t>(r) * ld_y;
      for (int c = 0; c < w.out; ++c) row[c] += w.bias[c];
    }
}

void activate(float* y, int ld_y, int rows, int cols, Activation act) {
  if (act == Activation::kNone) return;
  for (int r = 0; r < rows; ++r) {
    float* row = y + static_cast<std::ptrdiff_t>(r) * ld_y;
    switch (act) {
      case Activation::kRelu:
        for (int c = 0; c < cols; ++c) row[c] = std::max(row[c], 0.f);
        break;
      case Activation::kSigmoid:
        for (int c = 0; c < cols; ++c) row[c] = sigmoid(row[c]);
        break;
      case Activation::kTanh:
        for (int c = 0; c < cols; ++c) row[c] = std::tanh(row[c]);
        break;
      case Activation::kNone:
        break;
    }
  }
}

void dense(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w, Activation act) {
  if (act != Activation::kRelu || w.bias == nullptr) {
    linear(y, ld_y, x, ld_x, rows, w, false);
    activate(y, ld_y, rows, w.out, act);
    return;
  }
  // The common case (an MLP layer): one pass over the output for bias and ReLU together.
  if (rows <= 0) return;
  MapY Y(y, rows, w.out, Stride(ld_y));
  const MapX X(x, rows, w.in, Stride(ld_x));
  const MapX W(w.weight, w.out, w.in, Stride(w.stride()));
  Y.noalias() = X * W.transpose();
  for (int r = 0; r < rows; ++r) {
    float* row = y + static_cast<std::ptrdiff_t>(r) * ld_y;
    for (int c = 0; c < w.out; ++c) row[c] = std::max(row[c] + w.bias[c], 0.f);
  }
}

std::size_t mlp_scratch_floats(const Mlp& m, int rows) {
  return m.depth <= 1 ? 0 : 2 * static_cast<std::size_t>(rows) * static_cast<std::size_t>(m.max_width());
}

void mlp(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m, Activation act, float* scratch) {
  const int width = m.max_width();
  float* ping = scratch;
  float* pong = scratch + static_cast<std::ptrdiff_t>(rows) * width;
  const float* in = x;
  int ld_in = ld_x;
  for (int i = 0; i < m.depth; ++i) {
    const bool last = i + 1 == m.depth;
    float* out = last ? y : (i % 2 == 0 ? ping : pong);
    const int ld_out = last ? ld_y : width;
    dense(out, ld_out, in, ld_in, rows, m.layer[i], act);
    in = out;
    ld_in = ld_out;
  }
}

void dense_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w, Activation act,
                    bool accumulate, int num_threads) {
  const int blocks = (rows + kRowBlock - 1) / kRowBlock;
#pragma omp parallel for num_threads(thread_count(num_threads)) schedule(static) if (blocks > 1)
  for (int b = 0; b < blocks; ++b) {
    const int r0 = b * kRowBlock, n = std::min(kRowBlock, rows - r0);
    float* yb = y + static_cast<std::ptrdiff_t>(r0) * ld_y;
    linear(yb, ld_y, x + static_cast<std::ptrdiff_t>(r0) * ld_x, ld_x, n, w, accumulate);
    activate(yb, ld_y, n, w.out, act);
  }
}

std::size_t mlp_parallel_scratch_floats(const Mlp& m, int num_threads) {
  return static_cast<std::size_t>(thread_count(num_threads)) * mlp_scratch_floats(m, kRowBlock);
}

void mlp_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m, Activation act,
                  float* scratch, int num_threads) {
  const int blocks = (rows + kRowBlock - 1) / kRowBlock;
  const std::size_t per_thread = mlp_scratch_floats(m, kRowBlock);
#pragma omp parallel for num_threads(thread_count(num_threads)) schedule(static) if (blocks > 1)
  for (int b = 0; b < blocks; ++b) {
    const int r0 = b * kRowBlock, n = std::min(kRowBlock, rows - r0);
    mlp(y + static_cast<std::ptrdiff_t>(r0) * ld_y, ld_y, x + static_cast<std::ptrdiff_t>(r0) * ld_x, ld_x, n, m, act,
        scratch + per_thread * static_cast<std::size_t>(omp_get_thread_num()));
  }
}

}  // namespace dslo::layers
