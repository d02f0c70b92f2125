// The synthetic sequence generator: deterministic, geometrically consistent with its own
// ground truth, and readable by the KITTI readers.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include <catch2/catch.hpp>

#include "common/kitti_io.hpp"
#include "common/pose_io.hpp"
#include "synth/synth.hpp"
#include "tmp_dir.hpp"

using namespace dslo::tools;

namespace {
SynthOptions small_options() {
  SynthOptions o;
  o.frames = 6;
  o.columns = 360;
  return o;
}
}  // namespace

TEST_CASE("synthetic scans are deterministic and plausible", "[tools][synth]") {
  const SyntheticSequence a(small_options()), b(small_options());
  std::vector<float> pa, pb;
  a.scan(3, pa);
  b.scan(3, pb);
  CHECK(pa == pb);
  // 64 x 360 rays; most hit the ground or a structure within 80 m.
  const std::size_t n = pa.size() / 4;
  CHECK(n > 64 * 360 / 2);
  CHECK(n <= 64 * 360);
  std::size_t above_ground = 0;
  double min_range = 1e9, max_range = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double range = std::sqrt(pa[4 * i] * pa[4 * i] + pa[4 * i + 1] * pa[4 * i + 1] +
                                   pa[4 * i + 2] * pa[4 * i + 2]);
    min_range = std::min(min_range, range);
    max_range = std::max(max_range, range);
    if (pa[4 * i + 2] > -1.2f) ++above_ground;  // sensor is 1.73 m above the road
  }
  CHECK(min_range > 0.5);
  CHECK(max_range <= 80.1);      // 80 m maximum range plus noise
  CHECK(above_ground > n / 10);  // walls, cars, poles, not only ground

  SynthOptions other = small_options();
  other.seed = 2;
  std::vector<float> pc;
  SyntheticSequence(other).scan(3, pc);
  CHECK(pc != pa);
}

TEST_CASE("synthetic ground points lie on the world ground plane", "[tools][synth]") {
  // Checks the scan against the pose: ground returns (intensity 0.2), mapped to the world with
  // T_world_lidar, must have z = 0 up to the range noise (1 cm sd, so |z| < 6 cm).
  const SyntheticSequence seq(small_options());
  std::vector<float> points;
  for (int frame : {0, 5}) {
    seq.scan(frame, points);
    const Eigen::Isometry3d T = seq.T_world_lidar(frame);
    std::size_t ground = 0;
    double worst = 0;
    for (std::size_t i = 0; i < points.size(); i += 4) {
      if (points[i + 3] != 0.2f) continue;
      ++ground;
      const Eigen::Vector3d p_world = T * Eigen::Vector3d(points[i], points[i + 1], points[i + 2]);
      worst = std::max(worst, std::abs(p_world.z()));
    }
    CHECK(ground > 1000);
    CHECK(worst < 0.06);
  }
}

TEST_CASE("synthetic ground truth is in the KITTI camera-0 convention", "[tools][synth]") {
  const SyntheticSequence seq(small_options());
  CHECK(dslo::test::max_abs_diff(seq.ground_truth(0), Pose::Identity()) < 1e-12);
  // 10 m/s at 10 Hz: about 1 m forward (camera +z) a frame, little sideways or vertical motion.
  const Pose P5 = seq.ground_truth(5);
  CHECK(P5(2, 3) == Approx(5.0).epsilon(0.02));
  CHECK(std::abs(P5(0, 3)) < 0.5);
  CHECK(std::abs(P5(1, 3)) < 0.1);
  const Eigen::Matrix3d R = P5.topLeftCorner<3, 3>();
  CHECK((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-12);
}

TEST_CASE("a written synthetic sequence opens as a KITTI sequence", "[tools][synth]") {
  dslo::test::TempDir dir("synth");
  const std::string seq_dir = dir / "00";
  write_synthetic_sequence(seq_dir, small_options());
  const KittiSequence seq = open_kitti_sequence(seq_dir);
  CHECK(seq.scan_paths.size() == 6);
  CHECK(seq.timestamps.size() == 6);
  CHECK(seq.timestamps[1] == Approx(0.1));
  CHECK(dslo::test::max_abs_diff(seq.T_cam_lidar.matrix(), synthetic_T_cam_lidar().matrix()) <
        1e-11);
  std::vector<float> from_file, direct;
  read_velodyne_bin(seq.scan_paths[2], from_file);
  SyntheticSequence(small_options()).scan(2, direct);
  CHECK(from_file == direct);
  const std::string gt = find_ground_truth(seq_dir);
  REQUIRE_FALSE(gt.empty());
  CHECK(read_trajectory(gt).poses.size() == 6);
}
