#pragma once
// exp(x) for x <= 0 (softmax arguments a - max), and the gates' sigmoid and tanh built on it;
// branch-free so the compiler vectorises the loops that call them (std::exp and std::tanh stay
// scalar libm calls: 4-5 ms of a frame's CPU in the GRU / LSTM gates, bench/PROFILE.md section 2).
// A translation unit that calls them is compiled with -fno-trapping-math (kernels/CMakeLists.txt):
// GCC keeps the float -> int conversion scalar while FP traps are honoured.
//
// exp_nonpositive: Cody-Waite reduction x = n ln2 + r, |r| <= ln2/2, then a degree-6 polynomial
// for e^r and 2^n by exponent bits. Relative error below 3e-7
// (tests/kernels/test_reduce.cpp checks it against std::exp); x < -87 is clamped to -87 (e^-87
// ~ 1.6e-38, a negligible softmax weight), which keeps the function free of branches.
#include <cmath>
#include <cstdint>
#include <cstring>

namespace dslo::kernels {

namespace detail {
// e^x = 2^n (1 + q) for x <= 0: returns q and sets *scale = 2^n. q keeps full relative precision
// as x -> 0 (q ~ x), which expm1_nonpositive needs.
inline float exp_parts(float x, float* scale) {
  x = x < -87.f ? -87.f : x;  // a select, not a branch
  // The integer part from a copy clamped to <= 0: NaN (from a non-finite input upstream) or a
  // large x > 0 (outside the contract) would overflow the float -> int conversion (undefined
  // behaviour). The result still follows x, so NaN stays NaN.
  const float xn = x <= 0.f ? x : 0.f;
  const float n = static_cast<float>(
      static_cast<int>(xn * 1.44269504088896341f - 0.5f));       // floor(x / ln2 + 0.5)
  const float r = (x - n * 0.693359375f) - n * -2.12194440e-4f;  // ln2 split into hi + lo
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const std::int32_t bits = (static_cast<std::int32_t>(n) + 127) << 23;  // 2^n, n in [-126, 0]
  std::memcpy(scale, &bits, sizeof *scale);
  return (p * r) * r + r;
}
}  // namespace detail

inline float exp_nonpositive(float x) {
  float scale;
  const float q = detail::exp_parts(x, &scale);
  return (q + 1.f) * scale;
}

/// e^x - 1 for x <= 0 without the cancellation of exp(x) - 1 near 0: 2^n q + (2^n - 1), both
/// terms exact or small. Relative error below 1e-6; x < -87 gives -1.
inline float expm1_nonpositive(float x) {
  float scale;
  const float q = detail::exp_parts(x, &scale);
  return q * scale + (scale - 1.f);
}

/// 1 / (1 + e^-x) from e = e^-|x| (never overflows): 1 / (1 + e) for x >= 0, e / (1 + e) below.
/// Relative error below 1e-6 (tests/kernels/test_dense.cpp checks it against the formula in
/// double); NaN stays NaN, +-inf give 1 and ~1.6e-38.
inline float sigmoid_fast(float x) {
  const float e = exp_nonpositive(x > 0.f ? -x : x);
  const float r = 1.f / (1.f + e);
  return x >= 0.f ? r : e * r;
}

/// tanh(x) = sign(x) (-m) / (2 + m), m = e^-2|x| - 1 (expm1_nonpositive: no cancellation near 0,
/// where tanh(x) ~ x). Relative error below 1e-6 (tests/kernels/test_dense.cpp); NaN stays NaN,
/// +-inf give +-1, -0 stays -0.
inline float tanh_fast(float x) {
  const float a = x < 0.f ? -x : x;
  const float m = expm1_nonpositive(-2.f * a);
  const float t = -m / (2.f + m);
  return x < 0.f ? -t : t;
}

}  // namespace dslo::kernels
