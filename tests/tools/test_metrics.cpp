// The KITTI devkit metric, ATE and RPE on trajectories with hand-computable errors,
// and on the real KITTI ground truth in ../shared.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>

#include <Eigen/Geometry>
#include <catch2/catch.hpp>

#include "common/metrics.hpp"
#include "common/pose_io.hpp"
#include "dslo/error.hpp"

using dslo::tools::Pose;
using dslo::tools::PoseList;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// Frames on a straight line along camera z (forward), `spacing_m` apart, identity rotations.
PoseList straight_line(std::size_t frames, double spacing_m) {
  PoseList poses;
  for (std::size_t i = 0; i < frames; ++i) {
    Pose T = Pose::Identity();
    T(2, 3) = spacing_m * static_cast<double>(i);
    poses.push_back(T);
  }
  return poses;
}

Eigen::Matrix3d yaw(double angle_rad) {  // about camera y (vertical axis)
  return Eigen::AngleAxisd(angle_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
}

std::string kitti_poses_dir() { return std::string(DSLO_SHARED_DIR) + "/kitti/poses"; }

}  // namespace

TEST_CASE("identical trajectories give zero error", "[tools][metrics]") {
  PoseList gt;
  for (std::size_t i = 0; i < 1500; ++i) {  // a gentle curve, 1 m a frame
    Pose T = Pose::Identity();
    const double heading = 0.002 * static_cast<double>(i);
    T.topLeftCorner<3, 3>() = yaw(heading);
    T(0, 3) = 250.0 * (1.0 - std::cos(heading));
    T(2, 3) = 250.0 * std::sin(heading);
    gt.push_back(T);
  }
  const auto k = dslo::tools::kitti_metrics(gt, gt);
  REQUIRE(k.has_segments());
  CHECK(k.t_err_pct == Approx(0.0).margin(1e-9));
  CHECK(k.r_err_deg_per_100m == Approx(0.0).margin(1e-5));
  const auto a = dslo::tools::ate_rpe(gt, gt);
  CHECK(a.ate_rmse_m == Approx(0.0).margin(1e-9));
  CHECK(a.rpe_trans_rmse_m == Approx(0.0).margin(1e-12));
  CHECK(a.rpe_rot_rmse_deg == Approx(0.0).margin(1e-5));
}

TEST_CASE("a 1 % scale drift gives 1 % RTE and no rotational error", "[tools][metrics]") {
  // 0.05 m a frame over 1000 m. Every relative translation of the estimate is 1.01 times the
  // ground truth's, so the error of a segment is 0.01 * its chord; the chord exceeds L by less
  // than one frame spacing (the devkit's last frame is the first beyond L), hence
  // 1 % < t_err <= 1 % * (1 + 0.05 / 100).
  const PoseList gt = straight_line(20001, 0.05);
  PoseList est = gt;
  for (auto& T : est) T.topRightCorner<3, 1>() *= 1.01;
  const auto k = dslo::tools::kitti_metrics(est, gt);
  REQUIRE(k.has_segments());
  CHECK(k.t_err_pct > 1.0);
  CHECK(k.t_err_pct <= 1.0 * (1.0 + 0.05 / 100.0) + 1e-9);
  CHECK(k.r_err_deg_per_100m == Approx(0.0).margin(1e-9));
  for (const auto& row : k.per_length) {
    CHECK(row.segments > 0);
    CHECK(row.t_err_pct == Approx(1.0).epsilon(1e-3));
  }
}

TEST_CASE("a constant yaw drift gives the hand-computed RRE", "[tools][metrics]") {
  // Ground truth: 1000 frames on a straight line, exactly 1 m apart, so d_i = i exactly and
  // the last frame of a segment (f, L) is f + L + 1. The estimate has the same positions but
  // turns by delta = 0.001 rad about the vertical axis every frame, so the segment's rotation
  // error is (L + 1) * delta and r_err = (L + 1) * delta / L.
  // Segments start at f = 0, 10, ... with f + L + 1 <= 999, i.e. count_L = (998 - L) / 10 + 1:
  //   L:       100 200 300 400 500 600 700 800
  //   count_L:  90  80  70  60  50  40  30  20    (440 in all)
  // mean r_err = delta * (1 + (90/100 + 80/200 + 70/300 + 60/400 + 50/500 + 40/600 + 30/700
  //                             + 20/800) / 440)
  //            = delta * (1 + 1.9178571 / 440) = 1.00435877e-3 rad/m
  // RRE = 1.00435877e-3 * 180 / pi * 100 = 5.754552 deg/100 m.
  const double delta = 0.001;
  const PoseList gt = straight_line(1000, 1.0);
  PoseList est = gt;
  for (std::size_t i = 0; i < est.size(); ++i) {
    est[i].topLeftCorner<3, 3>() = yaw(delta * static_cast<double>(i));
  }
  const auto k = dslo::tools::kitti_metrics(est, gt);
  REQUIRE(k.segments.size() == 440);
  CHECK(k.r_err_deg_per_100m == Approx(5.754552).epsilon(1e-6));
  // Per length: (L + 1) / L * delta in deg/100 m; L = 100 -> 1.01 * 5.729578 = 5.786874.
  CHECK(k.per_length[0].segments == 90);
  CHECK(k.per_length[0].r_err_deg_per_100m == Approx(5.786874).epsilon(1e-6));
  CHECK(k.per_length[7].segments == 20);
}

TEST_CASE("segment end frames follow the devkit rule", "[tools][metrics]") {
  const std::vector<double> dist = {0, 40, 80, 100, 120, 200};
  CHECK(dslo::tools::last_frame_from_segment_length(dist, 0, 100) == 4);  // strictly beyond
  CHECK(dslo::tools::last_frame_from_segment_length(dist, 1, 100) == 5);
  CHECK(dslo::tools::last_frame_from_segment_length(dist, 2, 200) == -1);
}

TEST_CASE("short and mismatched trajectories are reported", "[tools][metrics]") {
  const PoseList gt = straight_line(50, 1.0);  // 49 m
  const auto k = dslo::tools::kitti_metrics(gt, gt);
  CHECK_FALSE(k.has_segments());
  CHECK(k.trajectory_length_m == Approx(49.0));
  const PoseList shorter(gt.begin(), gt.end() - 1);
  CHECK_THROWS_WITH(dslo::tools::kitti_metrics(shorter, gt),
                    Catch::Contains("estimate has 49 poses, ground truth 50"));
  CHECK_THROWS_AS(dslo::tools::ate_rpe(shorter, gt), dslo::Error);
}

TEST_CASE("ATE removes a rigid offset and measures what is left", "[tools][metrics]") {
  const PoseList gt = straight_line(200, 1.0);
  // A rigid motion of the whole estimate changes no relative pose and is aligned away.
  Pose M = Pose::Identity();
  M.topLeftCorner<3, 3>() = yaw(0.7);
  M.topRightCorner<3, 1>() = Eigen::Vector3d(5, -1, 30);
  PoseList moved;
  for (const auto& T : gt) moved.push_back(M * T);
  const auto a = dslo::tools::ate_rpe(moved, gt);
  CHECK(a.ate_rmse_m == Approx(0.0).margin(1e-9));
  CHECK(a.rpe_trans_rmse_m == Approx(0.0).margin(1e-9));
  // Alternating +-0.1 m sideways: no rigid motion removes it (zero mean, no trend), ATE = 0.1 m;
  // each frame-to-frame step is off by 0.2 m sideways, RPE = 0.2 m.
  PoseList zigzag = gt;
  for (std::size_t i = 0; i < zigzag.size(); ++i) zigzag[i](0, 3) = (i % 2 == 0) ? 0.1 : -0.1;
  const auto z = dslo::tools::ate_rpe(zigzag, gt);
  CHECK(z.ate_rmse_m == Approx(0.1).epsilon(1e-3));
  CHECK(z.rpe_trans_rmse_m == Approx(0.2).epsilon(1e-9));
}

TEST_CASE("RPE of a 1 % longer step and of a per-frame yaw", "[tools][metrics]") {
  const PoseList gt = straight_line(100, 1.0);
  PoseList est = straight_line(100, 1.01);  // every step 0.01 m too long
  CHECK(dslo::tools::ate_rpe(est, gt).rpe_trans_rmse_m == Approx(0.01).epsilon(1e-9));
  for (std::size_t i = 0; i < est.size(); ++i) {
    est[i] = gt[i];
    est[i].topLeftCorner<3, 3>() = yaw(0.01 * static_cast<double>(i));
  }
  // Every step rotates 0.01 rad = 0.572958 deg too much.
  CHECK(dslo::tools::ate_rpe(est, gt).rpe_rot_rmse_deg == Approx(0.572958).epsilon(1e-5));
}

TEST_CASE("the metric on real KITTI ground truth", "[tools][metrics][kitti]") {
  const std::string path = kitti_poses_dir() + "/00.txt";
  if (!std::filesystem::exists(path)) {
    WARN("skipped: KITTI ground truth not found at " << path);
    return;
  }
  const PoseList gt = dslo::tools::read_trajectory(path).poses;
  REQUIRE(gt.size() == 4541);

  const auto same = dslo::tools::kitti_metrics(gt, gt);
  REQUIRE(same.has_segments());
  CHECK(same.trajectory_length_m == Approx(3724).epsilon(0.01));  // sequence 00 is ~3.7 km
  CHECK(same.t_err_pct == Approx(0.0).margin(1e-6));
  CHECK(same.r_err_deg_per_100m == Approx(0.0).margin(1e-3));

  // Positions scaled by 1.01 (rotations kept): the error of a segment (f, l) is 1 % of its
  // chord |t_l - t_f|, which on this winding sequence is often well below L.
  PoseList scaled = gt;
  for (auto& T : scaled) T.topRightCorner<3, 1>() *= 1.01;
  const auto s = dslo::tools::kitti_metrics(scaled, gt);
  REQUIRE(s.segments.size() > 3000);
  double worst = 0;
  for (const auto& seg : s.segments) {
    const double chord =
        (gt[seg.last_frame].topRightCorner<3, 1>() - gt[seg.first_frame].topRightCorner<3, 1>())
            .norm();
    worst = std::max(worst, std::abs(seg.t_err - 0.01 * chord / seg.length_m));
  }
  CHECK(worst < 1e-7);  // KITTI rotations are orthonormal only to ~1e-6
  CHECK(s.t_err_pct > 0.3);
  CHECK(s.t_err_pct < 1.01);
  CHECK(s.r_err_deg_per_100m == Approx(0.0).margin(1e-3));

  // A rigid motion of the whole trajectory: relative poses unchanged, ATE aligned away.
  Pose M = Pose::Identity();
  M.topLeftCorner<3, 3>() = yaw(-1.2);
  M.topRightCorner<3, 1>() = Eigen::Vector3d(100, 2, -50);
  PoseList moved;
  for (const auto& T : gt) moved.push_back(M * T);
  CHECK(dslo::tools::kitti_metrics(moved, gt).t_err_pct == Approx(0.0).margin(1e-4));
  CHECK(dslo::tools::ate_rpe(moved, gt).ate_rmse_m == Approx(0.0).margin(1e-6));
}
