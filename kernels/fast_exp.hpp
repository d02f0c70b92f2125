#pragma once
// exp(x) for x <= 0 (softmax arguments a - max), branch-free so the compiler vectorises the loops
// that call it (std::exp stays a scalar libm call). Cody-Waite reduction x = n ln2 + r, |r| <=
// ln2/2, then a degree-6 polynomial for e^r and 2^n by exponent bits. Relative error below 3e-7
// (tests/kernels/test_reduce.cpp checks it against std::exp); x < -87 is clamped to -87 (e^-87
// ~ 1.6e-38, a negligible softmax weight), which keeps the function free of branches.
#include <cstdint>
#include <cstring>

namespace dslo::kernels {

inline float exp_nonpositive(float x) {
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
  p = (p * r) * r + r + 1.f;
  const std::int32_t bits = (static_cast<std::int32_t>(n) + 127) << 23;  // 2^n, n in [-126, 0]
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

}  // namespace dslo::kernels
