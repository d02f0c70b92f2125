#include "refine/registration.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "kernels/parallel.hpp"
#include "kernels/types.hpp"
#include "refine/lie.hpp"

namespace dslo::refine {

using kernels::sz;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;

namespace {

// The matches of points [first, first + count) at pose (R, t): f(J, r, w, arm) for each point that
// found a plane within the gate, with J the residual's Jacobian in (omega, v), r the residual
// [m], w its weight (voxel weight times the robust kernel's), d2 the squared metric residual. Three
// passes, so that the voxel lookups' memory accesses overlap: the points and their home slots
// (prefetched), the voxel indices (their cells prefetched), then the matches.
template <typename F>
void visit_matches(const VoxelMap& map, const float* xyz, int first, int count,
                   const Eigen::Matrix3d& R, const Eigen::Vector3d& t, double gate2, double k2,
                   F&& f) {
  constexpr int kBlock = Registration::kBlock;
  const double noise2 = map.options().plane_noise * map.options().plane_noise;
  Eigen::Vector3d arms[kBlock];
  std::uint64_t keys[kBlock];
  std::size_t homes[kBlock];
  std::int32_t voxel[kBlock];
  for (int j = 0; j < count; ++j) {
    const float* p = xyz + 3 * sz(first + j);
    arms[j] = R * Eigen::Vector3d(p[0], p[1], p[2]);  // q - sensor
    keys[j] = map.key_of(arms[j] + t);
    homes[j] = map.home(keys[j]);
    map.prefetch_slot(homes[j]);
  }
  for (int j = 0; j < count; ++j) {
    voxel[j] = map.find_at(homes[j], keys[j]);
    if (voxel[j] >= 0) map.prefetch_cell(voxel[j]);
  }
  for (int j = 0; j < count; ++j) {
    if (voxel[j] < 0) continue;
    const VoxelMap::Cell& cell = map.cell(voxel[j]);
    if (!cell.valid) continue;
    const Eigen::Vector3d& arm = arms[j];
    const Eigen::Vector3d q = arm + t;
    const Eigen::Vector3d normal(cell.normal[0], cell.normal[1], cell.normal[2]);
    const double r = normal.x() * (q.x() - cell.mean[0]) + normal.y() * (q.y() - cell.mean[1]) +
                     normal.z() * (q.z() - cell.mean[2]);
    const double wv = cell.weight;
    const double d2 = r * r * wv * noise2;
    if (!(d2 <= gate2)) continue;
    const double s = k2 / (k2 + d2);
    Vector6 J;
    J.head<3>() = arm.cross(normal);
    J.tail<3>() = normal;
    f(J, r, s * s * wv, arm, d2);
  }
}

}  // namespace

void Registration::reserve(int max_points) {
  partial_.resize(sz((std::max(max_points, 1) + kBlock - 1) / kBlock));
}

RegistrationResult Registration::run(const VoxelMap& map, const float* xyz, int n,
                                     const Eigen::Isometry3d& initial,
                                     const RegistrationParams& params) {
  RegistrationResult result;
  result.T = initial;
  n = std::min(n, static_cast<int>(partial_.size()) * kBlock);
  const int blocks = (n + kBlock - 1) / kBlock;
  const double gate2 = params.gate * params.gate;
  const double k2 = params.kernel * params.kernel;
  const double inlier2 = params.inlier_distance * params.inlier_distance;
  Matrix6d H;
  Vector6 g;
  double range2 = 0;
  for (int iteration = 0; iteration < params.max_iterations; ++iteration) {
    const Eigen::Matrix3d R = result.T.linear();
    const Eigen::Vector3d t = result.T.translation();
    kernels::parallel_for(blocks, params.num_threads, [&](int b, int) {
      Partial& part = partial_[sz(b)];
      part.H.setZero();
      part.g.setZero();
      part.range2 = 0;
      part.matched = 0;
      part.inliers = 0;
      const int first = b * kBlock;
      visit_matches(
          map, xyz, first, std::min(n, first + kBlock) - first, R, t, gate2, k2,
          [&](const Vector6& J, double r, double w, const Eigen::Vector3d& arm, double d2) {
            part.H.selfadjointView<Eigen::Upper>().rankUpdate(J, w);
            part.g.noalias() += (w * r) * J;
            part.range2 += arm.squaredNorm();
            ++part.matched;
            part.inliers += d2 <= inlier2;
          });
    });
    H.setZero();
    g.setZero();
    range2 = 0;
    int matched = 0, inliers = 0;
    for (int b = 0; b < blocks; ++b) {  // in block order: the same sums at any thread count
      const Partial& part = partial_[sz(b)];
      H += part.H;
      g += part.g;
      range2 += part.range2;
      matched += part.matched;
      inliers += part.inliers;
    }
    H.triangularView<Eigen::StrictlyLower>() = H.transpose();  // the blocks sum the upper half
    result.matched = matched;
    result.inliers = inliers;
    result.iterations = iteration + 1;
    if (matched < 6) break;  // nothing to solve; the caller rejects too few matches
    const Vector6 delta = H.ldlt().solve(-g);
    if (!delta.allFinite()) {
      result.finite = false;
      break;
    }
    const Eigen::Vector3d omega = delta.head<3>(), v = delta.tail<3>();
    const double angle = omega.norm();
    const Eigen::Matrix3d dR = angle > 0
                                   ? Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix()
                                   : Eigen::Matrix3d::Identity();
    result.T.linear() = dR * R;
    result.T.translation() = t + v;
    result.last_rotation = angle;
    result.last_translation = v.norm();
    if (angle < params.rotation_eps && v.norm() < params.translation_eps) {
      result.converged = true;
      break;
    }
  }
  if (result.matched < 6) return result;

  // Conditioning at the last linearisation, the rotation scaled to a displacement at the
  // matches' RMS range.
  result.rms_range = std::sqrt(range2 / result.matched);
  const double L = std::max(result.rms_range, 1.0);
  Vector6 scale;
  scale << L, L, L, 1, 1, 1;  // J . delta = (J / scale) . (scale * delta)
  const Matrix6d Hs = scale.cwiseInverse().asDiagonal() * H * scale.cwiseInverse().asDiagonal();
  Eigen::SelfAdjointEigenSolver<Matrix6d> eig(Hs);
  const double hi = eig.eigenvalues()(5);
  result.condition = hi > 0 ? std::max(eig.eigenvalues()(0), 0.0) / hi : 0.0;
  if (!std::isfinite(result.condition)) result.condition = 0;
  result.weakest = eig.eigenvectors().col(0);
  return result;
}

}  // namespace dslo::refine
