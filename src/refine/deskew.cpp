#include "refine/deskew.hpp"

#include <algorithm>
#include <cmath>

#include "refine/lie.hpp"

namespace dslo::refine {
namespace {
constexpr float kPi = 3.14159265358979f;
constexpr float kTwoPi = 2.f * kPi;
}  // namespace

float fast_atan2(float y, float x) {
  const float ax = std::fabs(x), ay = std::fabs(y);
  const float hi = std::max(ax, ay);
  if (hi == 0.f) return 0.f;
  const float z = std::min(ax, ay) / hi;  // [0, 1]
  const float z2 = z * z;
  // Minimax polynomial of atan on [0, 1] (odd, degree 11).
  float a =
      z *
      (0.99997726f +
       z2 * (-0.33262347f +
             z2 * (0.19354346f + z2 * (-0.11643287f + z2 * (0.05265332f + z2 * -0.01172120f)))));
  if (ay > ax) a = 0.5f * kPi - a;
  if (x < 0.f) a = kPi - a;
  return y < 0.f ? -a : a;
}

float scan_time(float x, float y, bool clockwise, float reference_azimuth) {
  float d = fast_atan2(y, x) - reference_azimuth;  // (-3 pi, 3 pi) for |reference| <= pi
  while (d > kPi) d -= kTwoPi;
  while (d <= -kPi) d += kTwoPi;
  float s = (clockwise ? -d : d) / kTwoPi;  // [-0.5, 0.5]
  if (s >= 0.5f) s -= 1.f;
  return s;
}

void Deskewer::set_motion(const Eigen::Isometry3d& M, bool clockwise, double reference_azimuth) {
  clockwise_ = clockwise;
  reference_ = static_cast<float>(std::remainder(reference_azimuth, 2.0 * 3.14159265358979));
  const Vector6d xi = se3_log(M);
  for (int k = 0; k < kSteps; ++k) {
    const double s = -0.5 + (k + 0.5) / kSteps;
    const Eigen::Isometry3d T = se3_exp(s * xi);
    Step& step = table_[static_cast<std::size_t>(k)];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) step.r[3 * r + c] = static_cast<float>(T.linear()(r, c));
      step.t[r] = static_cast<float>(T.translation()(r));
    }
  }
}

void Deskewer::apply(float* xyz, int n) const {
  for (int i = 0; i < n; ++i) {
    float* p = xyz + 3 * static_cast<std::ptrdiff_t>(i);
    const float s = scan_time(p[0], p[1], clockwise_, reference_);
    const int k = std::clamp(static_cast<int>((s + 0.5f) * kSteps), 0, kSteps - 1);
    const Step& T = table_[static_cast<std::size_t>(k)];
    const float x = p[0], y = p[1], z = p[2];
    p[0] = T.r[0] * x + T.r[1] * y + T.r[2] * z + T.t[0];
    p[1] = T.r[3] * x + T.r[4] * y + T.r[5] * z + T.t[1];
    p[2] = T.r[6] * x + T.r[7] * y + T.r[8] * z + T.t[2];
  }
}

}  // namespace dslo::refine
