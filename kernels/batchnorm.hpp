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

/// Plain serial references (two-pass variance, double sums, the mask read from y), for the tests.
void batchnorm_relu_forward_reference(float* y, float* mean, float* var, float* invstd,
                                      const float* x, const float* weight, const float* bias, int m,
                                      int c, float eps);
void batchnorm_relu_backward_reference(float* dx, float* dweight, float* dbias, const float* dy,
                                       const float* x, const float* y, const float* mean,
                                       const float* invstd, const float* weight, int m, int c);

}  // namespace dslo::kernels
