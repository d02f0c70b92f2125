// dslo_consumer_pcl WEIGHTS: three frames of a flat patch, as a pcl::PointCloud<pcl::PointXYZ>,
// through an installed libdslo's PCL adapter.
#include <dslo/dslo.hpp>
#include <dslo/pcl.hpp>

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <cstdio>

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const auto model = dslo::Model::load(argv[1]);
  dslo::Odometry odometry(model, Eigen::Isometry3d::Identity());
  pcl::PointCloud<pcl::PointXYZ> cloud;  // camera frame (y down): a patch 1 m below the sensor
  for (int i = 0; i < 6000; ++i)
    cloud.push_back(pcl::PointXYZ(0.25f * static_cast<float>(i % 60) - 7.f,
                                  0.9f - 0.001f * static_cast<float>(i % 7),
                                  0.25f * static_cast<float>(i / 60) - 12.f));
  int ok = 0;
  for (int t = 0; t < 3; ++t) {
    const dslo::FrameResult r = dslo::push_cloud(odometry, cloud, 0.1 * t);
    std::printf("frame %d: %s\n", t, dslo::to_string(r.status));
    ok += r.status == (t == 0 ? dslo::FrameStatus::kFirstFrame : dslo::FrameStatus::kOk);
  }
  return ok == 3 ? 0 : 1;
}
