#pragma once
// Quaternion algebra, rigid transforms and pose composition (docs/network.md "Pose head",
// docs/layer_graph.md "Numeric conventions" for the exact formulas and operation order).
// Quaternions are (w, x, y, z). Everything is float32, compiled without FMA contraction
// (warps feed the selecting kernels), serial, allocation-free and thread-safe.
namespace dslo::kernels {

struct Quaternion {
  float w = 1.f, x = 0.f, y = 0.f, z = 0.f;
};

/// A rigid pose: p' = R(q) p + t, t [m].
struct Pose {
  Quaternion q{};
  float t[3] = {0.f, 0.f, 0.f};
};

/// (w1, v1) * (w2, v2) = (w1 w2 - v1.v2, w1 v2 + w2 v1 + v1 x v2).
Quaternion quat_multiply(const Quaternion& a, const Quaternion& b);
Quaternion quat_conjugate(const Quaternion& q);
/// q / sqrt((w*w + x*x) + (y*y + z*z)); no epsilon (a zero quaternion gives NaN).
Quaternion quat_normalize(const Quaternion& q);
/// R (3x3 row-major) of a unit quaternion, the formula of docs/layer_graph.md, 2(a+b) as 2*(a+b).
void quat_to_rotation(float* R, const Quaternion& q);

/// out (n, 3): y_r = ((M_r0*x + M_r1*y) + M_r2*z) + t_r for each point of in, whose rows are
/// in_stride floats apart (3 for xyz, 4 for x y z intensity). M (3x3 row-major), t (3).
/// out may equal in when in_stride == 3.
void transform_points(float* out, const float* in, int in_stride, int n, const float* M,
                      const float* t);

/// warp(x; q, t) = R(q) x + t over xyz (n, 3) (docs/network.md "Conventions"), with R from
/// quat_to_rotation() and the element order of transform_points(). out may equal in.
void warp_points(float* out, const float* in, int n, const Pose& pose);

/// Composition of a head's residual with the pose that warped the source (docs/network.md "Pose
/// head"): q = normalize(q_d * q_c), t = R(q_d) t_c + t_d (element order of transform_points()).
Pose compose_pose(const Pose& residual, const Pose& current);

/// The motion of `pose` over `ratio` times its interval at the same rates: the rotation's angle
/// about the same axis and the translation, times the ratio (the straight-line part of the
/// screw: a frame's turn is small). In double inside; the result's w >= 0, as the network's
/// poses. ratio 2 of a rotation is q * q; ratio 1 is q normalised (sign-fixed), not q itself.
Pose scale_motion(const Pose& pose, double ratio);

/// The left-right mirror of camera-frame points (n, 3): x -> -x (M = diag(-1, 1, 1), its own
/// inverse; the world seen by a car driving the mirrored road). Exact; out may equal in.
void mirror_points(float* out, const float* in, int n);

/// The same mirror of a pose, M T M: the rotation (w, x, -y, -z), the translation (-t_x, t_y, t_z).
/// Exact (signs only), so a pose estimated on mirrored points maps back without rounding.
Pose mirror_pose(const Pose& pose);

/// The average of two poses: the rotations' geodesic midpoint (the slerp at 1/2: normalize(q_a +
/// q_b), q_b's sign chosen so that q_a . q_b >= 0) and the translations' mean. In double inside;
/// the result's w >= 0. Bit for bit symmetric in a and b, and mirror_pose of the average is the
/// average of the mirrored poses, bit for bit.
Pose pose_midpoint(const Pose& a, const Pose& b);

}  // namespace dslo::kernels
