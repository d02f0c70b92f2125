#include "refine/lie.hpp"

#include <algorithm>
#include <cmath>

namespace dslo::refine {
namespace {

// V = I + (1 - cos a) / a^2 [w]x + (a - sin a) / a^3 [w]x^2, with its Taylor series near a = 0.
Eigen::Matrix3d v_matrix(const Eigen::Vector3d& w) {
  const double a2 = w.squaredNorm();
  const Eigen::Matrix3d W = skew(w);
  double b, c;
  if (a2 < 1e-10) {
    b = 0.5 - a2 / 24.0;
    c = 1.0 / 6.0 - a2 / 120.0;
  } else {
    const double a = std::sqrt(a2);
    b = (1.0 - std::cos(a)) / a2;
    c = (a - std::sin(a)) / (a2 * a);
  }
  return Eigen::Matrix3d::Identity() + b * W + c * W * W;
}

Eigen::Matrix3d rotation_exp(const Eigen::Vector3d& w) {
  const double a = w.norm();
  if (a < 1e-12) return Eigen::Matrix3d::Identity() + skew(w);
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

Eigen::Vector3d rotation_log(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

}  // namespace

Eigen::Isometry3d se3_exp(const Vector6d& xi) {
  const Eigen::Vector3d w = xi.head<3>();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = rotation_exp(w);
  T.translation() = v_matrix(w) * xi.tail<3>();
  return T;
}

Vector6d se3_log(const Eigen::Isometry3d& T) {
  Vector6d xi;
  const Eigen::Vector3d w = rotation_log(T.linear());
  xi.head<3>() = w;
  xi.tail<3>() = v_matrix(w).inverse() * T.translation();
  return xi;
}

double rotation_angle(const Eigen::Isometry3d& T) {
  // Robust for angles near 0: from the trace, clamped.
  const double c = std::clamp((T.linear().trace() - 1.0) * 0.5, -1.0, 1.0);
  return std::acos(c);
}

}  // namespace dslo::refine
