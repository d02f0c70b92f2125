#include "metrics.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "dslo/error.hpp"

namespace dslo::tools {

namespace {
constexpr double kPi = 3.14159265358979323846;

void require_same_length(const PoseList& est, const PoseList& gt) {
  if (est.size() != gt.size()) {
    throw Error("trajectories differ in length: estimate has " + std::to_string(est.size()) +
                " poses, ground truth " + std::to_string(gt.size()));
  }
}
}  // namespace

std::vector<double> trajectory_distances(const PoseList& gt) {
  std::vector<double> dist;
  dist.reserve(gt.size());
  for (std::size_t i = 0; i < gt.size(); ++i) {
    if (i == 0) {
      dist.push_back(0.0);
      continue;
    }
    const Eigen::Vector3d step = gt[i].topRightCorner<3, 1>() - gt[i - 1].topRightCorner<3, 1>();
    dist.push_back(dist.back() + step.norm());
  }
  return dist;
}

long last_frame_from_segment_length(const std::vector<double>& dist, std::size_t first,
                                    double length_m) {
  for (std::size_t i = first; i < dist.size(); ++i) {
    if (dist[i] > dist[first] + length_m) return static_cast<long>(i);
  }
  return -1;
}

double rotation_angle(const Pose& T) {
  const double d = 0.5 * (T(0, 0) + T(1, 1) + T(2, 2) - 1.0);
  return std::acos(std::max(std::min(d, 1.0), -1.0));
}

KittiMetrics kitti_metrics(const PoseList& est, const PoseList& gt,
                           const KittiMetricOptions& options) {
  require_same_length(est, gt);
  if (options.step_size == 0) throw Error("kitti_metrics: step size must be > 0");
  KittiMetrics m;
  const std::vector<double> dist = trajectory_distances(gt);
  m.trajectory_length_m = dist.empty() ? 0.0 : dist.back();

  for (std::size_t first = 0; first < gt.size(); first += options.step_size) {
    for (double length : options.lengths_m) {
      const long last = last_frame_from_segment_length(dist, first, length);
      if (last < 0) continue;
      const auto l = static_cast<std::size_t>(last);
      const Pose delta_gt = gt[first].inverse() * gt[l];
      const Pose delta_est = est[first].inverse() * est[l];
      const Pose error = delta_est.inverse() * delta_gt;
      SegmentError s;
      s.first_frame = first;
      s.last_frame = l;
      s.length_m = length;
      s.t_err = error.topRightCorner<3, 1>().norm() / length;
      s.r_err = rotation_angle(error) / length;
      m.segments.push_back(s);
    }
  }

  double t_sum = 0, r_sum = 0;
  for (const auto& s : m.segments) {
    t_sum += s.t_err;
    r_sum += s.r_err;
  }
  const double to_pct = 100.0, to_deg100 = 180.0 / kPi * 100.0;
  if (!m.segments.empty()) {
    const auto n = static_cast<double>(m.segments.size());
    m.t_err_pct = t_sum / n * to_pct;
    m.r_err_deg_per_100m = r_sum / n * to_deg100;
  }
  for (double length : options.lengths_m) {
    LengthRow row;
    row.length_m = length;
    double t = 0, r = 0;
    for (const auto& s : m.segments) {
      if (s.length_m != length) continue;
      ++row.segments;
      t += s.t_err;
      r += s.r_err;
    }
    if (row.segments > 0) {
      row.t_err_pct = t / static_cast<double>(row.segments) * to_pct;
      row.r_err_deg_per_100m = r / static_cast<double>(row.segments) * to_deg100;
    }
    m.per_length.push_back(row);
  }
  return m;
}

AteRpe ate_rpe(const PoseList& est, const PoseList& gt) {
  require_same_length(est, gt);
  if (gt.size() < 2) throw Error("ATE/RPE need at least 2 poses, got " + std::to_string(gt.size()));
  AteRpe r;
  // Umeyama (1991) without scale, i.e. Horn's closed-form rigid alignment of est onto gt:
  // covariance of the centred positions, its SVD U D V^T, R = U S V^T with S fixing a
  // reflection, t = mean_gt - R mean_est. Fixed-size 3x3 arithmetic throughout.
  const auto n = static_cast<double>(gt.size());
  Eigen::Vector3d mean_est = Eigen::Vector3d::Zero(), mean_gt = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < gt.size(); ++i) {
    mean_est += est[i].topRightCorner<3, 1>();
    mean_gt += gt[i].topRightCorner<3, 1>();
  }
  mean_est /= n;
  mean_gt /= n;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // sum (gt - mean_gt)(est - mean_est)^T / n
  for (std::size_t i = 0; i < gt.size(); ++i) {
    covariance += (gt[i].topRightCorner<3, 1>() - mean_gt) *
                  (est[i].topRightCorner<3, 1>() - mean_est).transpose();
  }
  covariance /= n;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(covariance,
                                              Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) S(2, 2) = -1;
  const Eigen::Matrix3d R = svd.matrixU() * S * svd.matrixV().transpose();
  r.T_gt_est.topLeftCorner<3, 3>() = R;
  r.T_gt_est.topRightCorner<3, 1>() = mean_gt - R * mean_est;
  double sum_sq = 0;
  for (std::size_t i = 0; i < gt.size(); ++i) {
    const Eigen::Vector3d aligned =
        R * est[i].topRightCorner<3, 1>() + r.T_gt_est.topRightCorner<3, 1>();
    sum_sq += (aligned - gt[i].topRightCorner<3, 1>()).squaredNorm();
  }
  r.ate_rmse_m = std::sqrt(sum_sq / n);

  double t2 = 0, r2 = 0;
  for (std::size_t i = 0; i + 1 < gt.size(); ++i) {
    const Pose rel_gt = gt[i].inverse() * gt[i + 1];
    const Pose rel_est = est[i].inverse() * est[i + 1];
    const Pose error = rel_gt.inverse() * rel_est;
    t2 += error.topRightCorner<3, 1>().squaredNorm();
    const double angle_deg = rotation_angle(error) * 180.0 / kPi;
    r2 += angle_deg * angle_deg;
  }
  const auto pairs = static_cast<double>(gt.size() - 1);
  r.rpe_trans_rmse_m = std::sqrt(t2 / pairs);
  r.rpe_rot_rmse_deg = std::sqrt(r2 / pairs);
  return r;
}

}  // namespace dslo::tools
