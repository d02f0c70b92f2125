#pragma once
// Robust Gauss-Newton registration of a scan to the voxel map, from an initial pose.
//
// Residual of a scan point p posed at T: r = n . (T p - mean), the distance to the plane of the
// voxel T p falls in (voxel_map.hpp), weighed by the voxel's weight w_v. The metric residual
// d = |r| sqrt(w_v) plane_noise is |r| for a well-fitted plane; points with d > gate are not
// matched, the others weigh w_v (k^2 / (k^2 + d^2))^2 (Geman-McClure, scale k). Each step solves
// the 6x6 normal equations H delta = -g for delta = (omega, v), a rotation about the sensor's
// current position and a translation: R <- exp(omega) R, t <- t + v.
//
// Thread-count independence: the points are cut into fixed blocks of kBlock; each block sums its
// own H and g; the blocks are added in their order on the calling thread.
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "refine/voxel_map.hpp"

namespace dslo::refine {

struct RegistrationParams {
  int max_iterations = 20;
  double rotation_eps = 1e-4;     ///< [rad]
  double translation_eps = 1e-3;  ///< [m]
  double gate = 1.0;              ///< [m] largest metric residual matched
  double kernel = 0.33;           ///< [m] Geman-McClure scale
  double inlier_distance = 0.05;  ///< [m] a matched point this close to its plane is an inlier
  int num_threads = 1;
};

struct RegistrationResult {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  int iterations = 0;      ///< Gauss-Newton steps taken
  bool converged = false;  ///< the last step was below both eps
  bool finite = true;      ///< false: a step was not finite (T is then the last finite one)
  double last_rotation = 0, last_translation = 0;  ///< [rad], [m] the last step's size
  int matched = 0;                                 ///< points matched at the last linearisation
  /// of them within inlier_distance of their plane: how well a result fits, comparable between
  /// starts of the same scan (matched is not: it counts everything within the gate)
  int inliers = 0;
  double rms_range = 0;  ///< [m] RMS distance of the matched points from the sensor
  /// Smallest over largest eigenvalue of H at the last linearisation, with the rotation scaled
  /// to a displacement at rms_range (1: as well constrained in every direction as in the best).
  double condition = 0;
  Eigen::Matrix<double, 6, 1> weakest = Eigen::Matrix<double, 6, 1>::Zero();  ///< its eigenvector
};

class Registration {
 public:
  static constexpr int kBlock = 256;

  /// Room for scans of up to max_points points. Allocates.
  void reserve(int max_points);

  /// xyz (n, 3), n <= the reserved points, in the sensor frame; allocates nothing.
  RegistrationResult run(const VoxelMap& map, const float* xyz, int n,
                         const Eigen::Isometry3d& initial, const RegistrationParams& params);

 private:
  struct Partial {
    Eigen::Matrix<double, 6, 6> H;
    Eigen::Matrix<double, 6, 1> g;
    double range2;
    int matched;
    int inliers;
  };
  std::vector<Partial> partial_;  ///< (blocks)
};

}  // namespace dslo::refine
