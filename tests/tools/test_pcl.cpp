// The PCL adapter gives exactly the raw-array push's result, for the zero-copy path
// (pcl::PointXYZI, pcl::PointXYZ) and the copy path (a point type whose x, y, z are not adjacent).
#include <filesystem>
#include <string>
#include <vector>

#include <pcl/point_types.h>
#include <catch2/catch.hpp>

#include "dslo/model.hpp"
#include "dslo/odometry.hpp"
#include "dslo/pcl.hpp"
#include "synth/synth.hpp"

namespace {

/// A user point type with the coordinates out of order and a double in between.
struct ShuffledPoint {
  float z;
  double stamp;
  float x, y;
};

std::vector<std::vector<float>> synthetic_scans(int frames) {
  dslo::tools::SynthOptions o;
  o.frames = frames;
  o.columns = 360;
  const dslo::tools::SyntheticSequence seq(o);
  std::vector<std::vector<float>> scans(static_cast<std::size_t>(frames));
  for (int i = 0; i < frames; ++i) seq.scan(i, scans[static_cast<std::size_t>(i)]);
  return scans;
}

template <typename PointT, typename Fill>
pcl::PointCloud<PointT> to_cloud(const std::vector<float>& scan, Fill fill) {
  pcl::PointCloud<PointT> cloud;
  for (std::size_t i = 0; i + 3 < scan.size(); i += 4) {
    PointT p{};
    fill(p, scan[i], scan[i + 1], scan[i + 2], scan[i + 3]);
    cloud.push_back(p);
  }
  return cloud;
}

}  // namespace

TEST_CASE("push_cloud equals the raw-array push", "[tools][pcl]") {
  const std::string weights = std::string(DSLO_TEST_DATA_DIR) + "/golden_small_weights.safetensors";
  if (!std::filesystem::exists(weights)) {
    WARN("skipped: no test model at " << weights);
    return;
  }
  const auto model = dslo::Model::load(weights);
  const Eigen::Isometry3d Tr = dslo::tools::synthetic_T_cam_lidar();
  const auto scans = synthetic_scans(3);

  dslo::Odometry raw(model, Tr), xyzi(model, Tr), xyz(model, Tr), shuffled(model, Tr);
  for (std::size_t f = 0; f < scans.size(); ++f) {
    const double stamp = 0.1 * static_cast<double>(f);
    const auto& scan = scans[f];
    const dslo::FrameResult expected = raw.push(scan.data(), scan.size() / 4, 4, stamp);

    const auto cloud_i =
        to_cloud<pcl::PointXYZI>(scan, [](auto& p, float x, float y, float z, float i) {
          p.x = x;
          p.y = y;
          p.z = z;
          p.intensity = i;
        });
    const auto cloud = to_cloud<pcl::PointXYZ>(scan, [](auto& p, float x, float y, float z, float) {
      p.x = x;
      p.y = y;
      p.z = z;
    });
    const auto cloud_s =
        to_cloud<ShuffledPoint>(scan, [](auto& p, float x, float y, float z, float) {
          p.x = x;
          p.y = y;
          p.z = z;
          p.stamp = 1.0;
        });
    REQUIRE(cloud_i.size() == scan.size() / 4);

    for (const dslo::FrameResult& got :
         {dslo::push_cloud(xyzi, cloud_i, stamp), dslo::push_cloud(xyz, cloud, stamp),
          dslo::push_cloud(shuffled, cloud_s, stamp)}) {
      CHECK(got.status == expected.status);
      CHECK(got.points_in == expected.points_in);
      CHECK(got.points_kept == expected.points_kept);
      // Same coordinates in the same order: the same computation, bit for bit.
      CHECK(got.T_world_cur.matrix() == expected.T_world_cur.matrix());
      CHECK(got.T_prev_cur.matrix() == expected.T_prev_cur.matrix());
    }
    if (f > 0) CHECK(expected.ok());
  }

  // The header overload reads PCL's microsecond stamp; an empty cloud is an empty frame.
  pcl::PointCloud<pcl::PointXYZI> empty;
  empty.header.stamp = 1500000;  // 1.5 s
  const dslo::FrameResult r = dslo::push_cloud(xyzi, empty);
  CHECK(r.status == dslo::FrameStatus::kEmptyFrame);
  CHECK(r.timestamp == 1.5);
}
