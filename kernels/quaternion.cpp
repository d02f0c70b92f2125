// Quaternions, transforms, pose composition. Compiled with -ffp-contract=off: warped points
// feed the selecting kernels, so every product and sum rounds as written (layer_graph.md).
#include "kernels/quaternion.hpp"

#include <cmath>
#include <cstddef>

namespace dslo::kernels {

Quaternion quat_multiply(const Quaternion& a, const Quaternion& b) {
  // (w1 w2 - v1.v2, w1 v2 + w2 v1 + v1 x v2)
  Quaternion r;
  r.w = a.w * b.w - ((a.x * b.x + a.y * b.y) + a.z * b.z);
  r.x = (a.w * b.x + b.w * a.x) + (a.y * b.z - a.z * b.y);
  r.y = (a.w * b.y + b.w * a.y) + (a.z * b.x - a.x * b.z);
  r.z = (a.w * b.z + b.w * a.z) + (a.x * b.y - a.y * b.x);
  return r;
}

Quaternion quat_conjugate(const Quaternion& q) { return Quaternion{q.w, -q.x, -q.y, -q.z}; }

Quaternion quat_normalize(const Quaternion& q) {
  const float norm = std::sqrt((q.w * q.w + q.x * q.x) + (q.y * q.y + q.z * q.z));
  return Quaternion{q.w / norm, q.x / norm, q.y / norm, q.z / norm};
}

void quat_to_rotation(float* R, const Quaternion& q) {
  const float xx = q.x * q.x, yy = q.y * q.y, zz = q.z * q.z;
  const float xy = q.x * q.y, xz = q.x * q.z, yz = q.y * q.z;
  const float wx = q.w * q.x, wy = q.w * q.y, wz = q.w * q.z;
  R[0] = 1.f - 2.f * (yy + zz);
  R[1] = 2.f * (xy - wz);
  R[2] = 2.f * (xz + wy);
  R[3] = 2.f * (xy + wz);
  R[4] = 1.f - 2.f * (xx + zz);
  R[5] = 2.f * (yz - wx);
  R[6] = 2.f * (xz - wy);
  R[7] = 2.f * (yz + wx);
  R[8] = 1.f - 2.f * (xx + yy);
}

void transform_points(float* out, const float* in, int in_stride, int n, const float* M,
                      const float* t) {
  for (int i = 0; i < n; ++i) {
    const float* p = in + static_cast<std::size_t>(i) * in_stride;
    const float x = p[0], y = p[1], z = p[2];  // read first: out may alias in
    float* o = out + 3 * static_cast<std::size_t>(i);
    o[0] = ((M[0] * x + M[1] * y) + M[2] * z) + t[0];
    o[1] = ((M[3] * x + M[4] * y) + M[5] * z) + t[1];
    o[2] = ((M[6] * x + M[7] * y) + M[8] * z) + t[2];
  }
}

void warp_points(float* out, const float* in, int n, const Pose& pose) {
  float R[9];
  quat_to_rotation(R, pose.q);
  transform_points(out, in, 3, n, R, pose.t);
}

Pose compose_pose(const Pose& residual, const Pose& current) {
  Pose composed;
  composed.q = quat_normalize(quat_multiply(residual.q, current.q));
  float R[9];
  quat_to_rotation(R, residual.q);
  transform_points(composed.t, current.t, 3, 1, R, residual.t);
  return composed;
}

Pose scale_motion(const Pose& pose, double ratio) {
  double w = pose.q.w, v[3] = {pose.q.x, pose.q.y, pose.q.z};
  if (w < 0) {  // the same rotation, by its shorter angle
    w = -w;
    for (double& c : v) c = -c;
  }
  const double sin_half = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  const double half = ratio * std::atan2(sin_half, w);  // half the scaled angle
  // v / sin_half is the axis; below 1e-12 the angle is 0 to double precision (identity).
  const double k = sin_half > 1e-12 ? std::sin(half) / sin_half : 0.0;
  double scaled[4] = {std::cos(half), k * v[0], k * v[1], k * v[2]};
  if (scaled[0] < 0)
    for (double& c : scaled) c = -c;
  Pose out;
  out.q = Quaternion{static_cast<float>(scaled[0]), static_cast<float>(scaled[1]),
                     static_cast<float>(scaled[2]), static_cast<float>(scaled[3])};
  for (int i = 0; i < 3; ++i) out.t[i] = static_cast<float>(ratio * static_cast<double>(pose.t[i]));
  return out;
}

void mirror_points(float* out, const float* in, int n) {
  for (std::size_t i = 0; i < 3 * static_cast<std::size_t>(n); i += 3) {
    out[i] = -in[i];
    out[i + 1] = in[i + 1];
    out[i + 2] = in[i + 2];
  }
}

Pose mirror_pose(const Pose& pose) {
  Pose out;
  out.q = Quaternion{pose.q.w, pose.q.x, -pose.q.y, -pose.q.z};
  out.t[0] = -pose.t[0];
  out.t[1] = pose.t[1];
  out.t[2] = pose.t[2];
  return out;
}

Pose pose_midpoint(const Pose& a, const Pose& b) {
  const double qa[4] = {a.q.w, a.q.x, a.q.y, a.q.z};
  double qb[4] = {b.q.w, b.q.x, b.q.y, b.q.z};
  // The dot product's terms in (w, x, y, z) order either way round: the same sign for (a, b)
  // and (b, a), and for their mirrors (y and z change sign in both factors).
  const double dot = ((qa[0] * qb[0] + qa[1] * qb[1]) + qa[2] * qb[2]) + qa[3] * qb[3];
  const double sign = dot < 0 ? -1.0 : 1.0;  // the same rotation, on the nearer hemisphere
  double sum[4];
  for (int i = 0; i < 4; ++i) sum[i] = qa[i] + sign * qb[i];
  // a - b for (a, b) is -(b - a) for (b, a): the sign fix below makes them equal.
  if (sum[0] < 0)
    for (double& c : sum) c = -c;
  const double norm =
      std::sqrt((sum[0] * sum[0] + sum[1] * sum[1]) + (sum[2] * sum[2] + sum[3] * sum[3]));
  Pose out;
  out.q = Quaternion{static_cast<float>(sum[0] / norm), static_cast<float>(sum[1] / norm),
                     static_cast<float>(sum[2] / norm), static_cast<float>(sum[3] / norm)};
  for (int i = 0; i < 3; ++i)
    out.t[i] =
        static_cast<float>(0.5 * (static_cast<double>(a.t[i]) + static_cast<double>(b.t[i])));
  return out;
}

}  // namespace dslo::kernels
