#pragma once
// SE(3) helpers of the refinement: the exponential and logarithm of a rigid motion, as a twist
// xi = (omega [rad], v [m]) with T = exp(xi) (rotation first, then translation, as in
// Eigen::Isometry3d). Doubles throughout.
#include <Eigen/Geometry>

namespace dslo::refine {

using Vector6d = Eigen::Matrix<double, 6, 1>;

/// [w]x, the cross-product matrix: skew(w) * p == w.cross(p).
inline Eigen::Matrix3d skew(const Eigen::Vector3d& w) {
  Eigen::Matrix3d S;
  S << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return S;
}

/// exp of a twist: the rotation by Rodrigues, the translation through SE(3)'s V matrix.
Eigen::Isometry3d se3_exp(const Vector6d& xi);

/// The twist of a rigid motion (rotation angle below pi), the inverse of se3_exp.
Vector6d se3_log(const Eigen::Isometry3d& T);

/// Rotation angle [rad] of T.
double rotation_angle(const Eigen::Isometry3d& T);

/// How far T moves a point at `range` from the origin, at most [m]: its translation plus its
/// rotation as an arc at that range. One number for "how different are two poses".
inline double displacement_at(const Eigen::Isometry3d& T, double range) {
  return T.translation().norm() + range * rotation_angle(T);
}

}  // namespace dslo::refine
