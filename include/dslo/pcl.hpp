#pragma once
// PCL adapter: push a pcl::PointCloud<PointT> into a dslo::Odometry. Header-only; link the
// CMake target dslo_pcl (which brings PCL's include paths). The core library never sees PCL.
//
// Any point type with float members x, y, z works (pcl::PointXYZ, PointXYZI, PointXYZRGB,
// PointNormal, user types). When x, y, z are adjacent floats and the point's size is a whole
// number of floats, which holds for every PCL_ADD_POINT4D type, the cloud's memory is read in
// place (zero copy) with a stride of sizeof(PointT) / sizeof(float). Otherwise x, y, z are
// copied into a per-thread scratch buffer that is reused across calls.
#include <cstddef>
#include <cstdint>
#include <vector>

#include <pcl/point_cloud.h>

#include "dslo/odometry.hpp"

namespace dslo {

namespace pcl_detail {

/// True when p.y and p.z follow p.x directly, so a cloud can be read as a strided float array.
template <typename PointT>
bool xyz_contiguous(const PointT& p) {
  const float* x = &p.x;
  return &p.y == x + 1 && &p.z == x + 2;
}

}  // namespace pcl_detail

/// Pushes `cloud` (sensor frame [m]) as one scan; the same result as
/// `odometry.push(xyz, cloud.size(), stride, timestamp)` on the same coordinates.
/// An empty cloud is pushed as an empty scan (status kEmptyFrame).
template <typename PointT>
FrameResult push_cloud(Odometry& odometry, const ::pcl::PointCloud<PointT>& cloud,
                       double timestamp) {
  const std::size_t n = cloud.size();
  if (n == 0) return odometry.push(nullptr, 0, 3, timestamp);
  if constexpr (sizeof(PointT) % sizeof(float) == 0) {
    if (pcl_detail::xyz_contiguous(cloud.points[0])) {
      return odometry.push(&cloud.points[0].x, n, sizeof(PointT) / sizeof(float), timestamp);
    }
  }
  thread_local std::vector<float> scratch;  // x, y, z a point; capacity kept between calls
  scratch.resize(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    scratch[3 * i] = cloud.points[i].x;
    scratch[3 * i + 1] = cloud.points[i].y;
    scratch[3 * i + 2] = cloud.points[i].z;
  }
  return odometry.push(scratch.data(), n, 3, timestamp);
}

/// As above, with the timestamp taken from the cloud's header (PCL stamps are microseconds).
template <typename PointT>
FrameResult push_cloud(Odometry& odometry, const ::pcl::PointCloud<PointT>& cloud) {
  return push_cloud(odometry, cloud, static_cast<double>(cloud.header.stamp) * 1e-6);
}

}  // namespace dslo
