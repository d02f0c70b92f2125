// dslo_consumer WEIGHTS: three frames of a flat patch through an installed libdslo.
#include <dslo/dslo.hpp>

#include <cstdio>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const auto model = dslo::Model::load(argv[1]);
  const Eigen::Isometry3d T_cam_lidar = Eigen::Isometry3d::Identity();
  dslo::Odometry odometry(model, T_cam_lidar);
  std::vector<float> points;  // x, y, z in the camera frame (y down): a patch 1 m below the sensor
  for (int i = 0; i < 6000; ++i)
    for (const float v :
         {0.25f * static_cast<float>(i % 60) - 7.f, 0.9f - 0.001f * static_cast<float>(i % 7),
          0.25f * static_cast<float>(i / 60) - 12.f})
      points.push_back(v);
  int ok = 0;
  for (int t = 0; t < 3; ++t) {
    const dslo::FrameResult r = odometry.push(points.data(), points.size() / 3, 3, 0.1 * t);
    const Eigen::Isometry3d T_world_cur = r.T_world_cur;  // converts from dslo::Isometry3
    std::printf("frame %d: %s, |t| = %.4f m (libdslo %s)\n", t, dslo::to_string(r.status),
                T_world_cur.translation().norm(), DSLO_VERSION_STRING);
    ok += r.status == (t == 0 ? dslo::FrameStatus::kFirstFrame : dslo::FrameStatus::kOk);
  }
  return ok == 3 ? 0 : 1;
}
