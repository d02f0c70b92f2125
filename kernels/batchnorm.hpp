#pragma once
// BatchNorm (training mode: batch statistics) followed by ReLU, forward and backward, on
// channels-last rows: x (m, c) row-major, statistics per channel over the m rows. The trainer's
// MLP layer (1x1 convolution, BatchNorm, ReLU; python/dslo_train/fast.py) calls these through the
// Python bindings; the engine never does (its weights are folded).
//
//   forward:  mean, var = mean and biased variance of x per channel (one pass)
//             invstd = 1 / sqrt(var + eps)
//             y = max(0, x * scale + shift), scale = invstd * weight, shift = bias - mean * scale
//   backward: g = dy where y > 0 (recomputed from x as x * scale + shift > 0), else 0;
//             xhat = (x - mean) * invstd
//             dbias = sum_rows g, dweight = sum_rows g * xhat
//             dx = weight * invstd * (g - dbias / m - xhat * dweight / m)
//
// Sums run in float over fixed blocks of kBatchNormBlockRows rows (vectorised), the blocks added
// in double in block order, so results do not depend on the thread count (and are closer to a
// float64 computation than torch's float32 BatchNorm backward, measured at m = 49152). No
// allocation beyond the caller's scratch.
#include <cstddef>

#include "kernels/types.hpp"

namespace dslo::kernels {

constexpr int kBatchNormBlockRows = 1024;

/// Floats of scratch the two kernels need (totals, coefficients, 2c partial sums a block).
std::size_t batchnorm_scratch_floats(int m, int c);

/// y (m, c) may alias nothing; mean, var, invstd (c) out. m >= 1, c >= 1 (std::invalid_argument).
void batchnorm_relu_forward(float* y, float* mean, float* var, float* invstd, const float* x,
                            const float* weight, const float* bias, int m, int c, float eps,
                            float* scratch, int num_threads);

/// dx (m, c) aliases no input; dweight, dbias (c) out; x is the forward's input, mean and invstd
/// its outputs, weight and bias its parameters (the forward's y is not needed).
void batchnorm_relu_backward(float* dx, float* dweight, float* dbias, const float* dy,
                             const float* x, const float* mean, const float* invstd,
                             const float* weight, const float* bias, int m, int c, float* scratch,
                             int num_threads);

/// The last layer of a grouped MLP and its max over the k neighbours, fused: x (groups * k, c) is
/// `groups` groups of k consecutive rows; the statistics are batchnorm_relu_forward's over all
/// groups * k rows, and per group and channel out = max_j y_j with y_j = max(0, x_j * scale +
/// shift) as batchnorm_relu_forward rounds it (so out is exactly max over k of its y), arg the
/// first j of that maximum (torch's max over a dimension on the CPU picks the first too). y is
/// never written. out, arg (groups, c). groups >= 1, k >= 1, c >= 1 (std::invalid_argument).
/// Scratch: batchnorm_scratch_floats(groups * k, c).
void batchnorm_relu_max_forward(float* out, Index* arg, float* mean, float* var, float* invstd,
                                const float* x, const float* weight, const float* bias, int groups,
                                int k, int c, float eps, float* scratch, int num_threads);

/// The gradients of batchnorm_relu_max_forward from dout (groups, c): the max passes dout to
/// row arg of its group where that row's y > 0 (recomputed from x), every other row of the
/// group gets 0; then batchnorm_relu_backward's formulas over the groups * k rows, the two sums
/// taken over the groups' chosen rows only (the others are 0). dx (groups * k, c) aliases no
/// input. Scratch: batchnorm_scratch_floats(groups * k, c).
void batchnorm_relu_max_backward(float* dx, float* dweight, float* dbias, const float* dout,
                                 const Index* arg, const float* x, const float* mean,
                                 const float* invstd, const float* weight, const float* bias,
                                 int groups, int k, int c, float* scratch, int num_threads);

/// Plain serial references (two-pass variance, double sums, the mask read from y), for the tests.
void batchnorm_relu_forward_reference(float* y, float* mean, float* var, float* invstd,
                                      const float* x, const float* weight, const float* bias, int m,
                                      int c, float eps);
void batchnorm_relu_backward_reference(float* dx, float* dweight, float* dbias, const float* dy,
                                       const float* x, const float* y, const float* mean,
                                       const float* invstd, const float* weight, int m, int c);

}  // namespace dslo::kernels
