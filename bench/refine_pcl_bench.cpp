// dslo_refine_pcl_bench SEQUENCE_DIR: the refinement's own voxel hash against PCL (FLANN's KD
// tree, PCL's voxel grid and GICP) on the same scans, for docs/refinement.md "Map search".
// Built only where PCL is found; the library never needs PCL or FLANN.
//   1. downsampling a full scan at 0.5 m: refine::VoxelDownsampler vs pcl::VoxelGrid;
//   2. the map search of one registration iteration: the voxel hash (a point's own voxel) vs a
//      KD tree over the map's plane centres (pcl::KdTreeFLANN, 1 nearest), build and queries;
//   3. one scan-to-map registration: refine::Registration vs pcl::GeneralizedIterativeClosestPoint
//      (source 1 m grid, target the map's plane centres), from the same perturbed start.
// The map is built by the stage itself from the ground-truth motion over the first frames.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>

#include "common/kitti_io.hpp"
#include "common/pose_io.hpp"
#include "refine/downsample.hpp"
#include "refine/lie.hpp"
#include "refine/refiner.hpp"
#include "refine/registration.hpp"

namespace {

using Clock = std::chrono::steady_clock;
double ms(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

// A pose file's or calib.txt's transform with its rotation made orthonormal (the files hold
// ~9 digits): the map's poses must not inherit the rounding.
Eigen::Isometry3d rigid(const Eigen::Matrix4d& M) {
  Eigen::Isometry3d T(M);
  T.linear() =
      Eigen::Quaterniond(Eigen::Matrix3d(M.topLeftCorner<3, 3>())).normalized().toRotationMatrix();
  return T;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: dslo_refine_pcl_bench SEQUENCE_DIR [FIRST=100] [FRAMES=20]\n");
    return 2;
  }
  const std::string seq = argv[1];
  const int first = argc > 2 ? std::atoi(argv[2]) : 100;
  const int frames = argc > 3 ? std::atoi(argv[3]) : 20;
  std::vector<Eigen::Isometry3d> gt;
  for (const auto& M : dslo::tools::read_trajectory(seq + "/poses.txt").poses)
    gt.push_back(rigid(M));
  const Eigen::Isometry3d Tr = rigid(dslo::tools::read_calib_tr(seq + "/calib.txt").matrix());
  const Eigen::Isometry3d Tr_inv = Tr.inverse();
  auto scan_path = [&](int i) {
    char name[32];
    std::snprintf(name, sizeof name, "/velodyne/%06d.bin", i);
    return seq + name;
  };
  auto lidar_pose = [&](int i) { return Tr_inv * gt[static_cast<std::size_t>(i)] * Tr; };

  dslo::RefineOptions o;
  o.enabled = true;
  o.deskew = false;  // simulated scans are instantaneous
  dslo::refine::Refiner refiner(o, 1);
  dslo::refine::VoxelDownsampler grid, source_grid;
  grid.reserve(1 << 17);
  source_grid.reserve(1 << 17);
  std::vector<float> ds(3 << 17), src(3 << 17);
  dslo::refine::Registration registration;
  registration.reserve(1 << 17);
  std::vector<double> t_ds_own, t_ds_pcl, t_hash, t_tree_build, t_tree_query, t_reg_own, t_reg_pcl,
      e_own, e_pcl, e_start;
  std::size_t points = 0, own_points = 0, pcl_points = 0, map_planes = 0;
  int hash_hits = 0, tree_hits = 0, queries = 0;
  for (int i = 0; i < first + frames; ++i) {
    std::vector<float> raw;
    dslo::tools::read_velodyne_bin(scan_path(i), raw);
    const Eigen::Isometry3d truth = lidar_pose(0).inverse() * lidar_pose(i);
    if (i >= first) {
      // 1. downsampling
      auto t0 = Clock::now();
      const int m = grid.downsample(ds.data(), raw.data(), raw.size() / 4, 4, o.scan_voxel,
                                    o.min_range, o.max_range);
      t_ds_own.push_back(ms(t0));
      pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
      cloud->reserve(raw.size() / 4);
      for (std::size_t k = 0; k + 3 < raw.size(); k += 4) {
        const float r2 = raw[k] * raw[k] + raw[k + 1] * raw[k + 1] + raw[k + 2] * raw[k + 2];
        if (r2 >= 4.f && r2 <= 1e4f) cloud->push_back({raw[k], raw[k + 1], raw[k + 2]});
      }
      pcl::PointCloud<pcl::PointXYZ> filtered;
      t0 = Clock::now();
      pcl::VoxelGrid<pcl::PointXYZ> vg;
      vg.setInputCloud(cloud);
      const float leaf = static_cast<float>(o.scan_voxel);
      vg.setLeafSize(leaf, leaf, leaf);
      vg.filter(filtered);
      t_ds_pcl.push_back(ms(t0));
      points += cloud->size();
      own_points += static_cast<std::size_t>(m);
      pcl_points += filtered.size();

      // 2. the map search: source at the 1 m grid, posed at the truth
      const int n = source_grid.downsample(src.data(), ds.data(), static_cast<std::size_t>(m), 3,
                                           o.source_voxel, 0.0, 1e9);
      const dslo::refine::VoxelMap& map = refiner.map();
      std::vector<Eigen::Vector3d> q(static_cast<std::size_t>(n));
      for (int k = 0; k < n; ++k)
        q[static_cast<std::size_t>(k)] =
            truth * Eigen::Vector3d(src[3 * k], src[3 * k + 1], src[3 * k + 2]);
      t0 = Clock::now();
      int hits = 0;
      for (const auto& p : q) {
        const auto* cell = map.find(p);
        hits += cell != nullptr && cell->valid;
      }
      t_hash.push_back(ms(t0));
      hash_hits += hits;
      queries += n;
      pcl::PointCloud<pcl::PointXYZ>::Ptr centres(new pcl::PointCloud<pcl::PointXYZ>);
      for (int v = 0; v < map.size(); ++v) {
        const auto& c = map.cell(v);
        if (c.valid)
          centres->push_back({static_cast<float>(c.mean[0]), static_cast<float>(c.mean[1]),
                              static_cast<float>(c.mean[2])});
      }
      map_planes += centres->size();
      t0 = Clock::now();
      pcl::KdTreeFLANN<pcl::PointXYZ> tree;
      tree.setInputCloud(centres);
      t_tree_build.push_back(ms(t0));
      std::vector<int> idx(1);
      std::vector<float> d2(1);
      t0 = Clock::now();
      hits = 0;
      for (const auto& p : q) {
        const pcl::PointXYZ pt{static_cast<float>(p.x()), static_cast<float>(p.y()),
                               static_cast<float>(p.z())};
        hits += tree.nearestKSearch(pt, 1, idx, d2) == 1 && d2[0] <= 1.0f;
      }
      t_tree_query.push_back(ms(t0));
      tree_hits += hits;

      // 3. one registration from the same start (0.3 m, 1 deg off)
      dslo::refine::Vector6d xi;
      xi << 0.0, 0.0, 0.0175, 0.3, -0.2, 0.05;
      const Eigen::Isometry3d start = truth * dslo::refine::se3_exp(xi);
      dslo::refine::RegistrationParams p;
      p.gate = 1.0;
      p.kernel = 0.33;
      t0 = Clock::now();
      const auto own = registration.run(map, src.data(), n, start, p);
      t_reg_own.push_back(ms(t0));
      pcl::PointCloud<pcl::PointXYZ>::Ptr source(new pcl::PointCloud<pcl::PointXYZ>);
      for (int k = 0; k < n; ++k) source->push_back({src[3 * k], src[3 * k + 1], src[3 * k + 2]});
      pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
      pcl::PointCloud<pcl::PointXYZ> aligned;
      t0 = Clock::now();
      gicp.setInputSource(source);
      gicp.setInputTarget(centres);
      gicp.setMaxCorrespondenceDistance(1.0);
      gicp.setMaximumIterations(20);
      gicp.align(aligned, start.matrix().cast<float>());
      t_reg_pcl.push_back(ms(t0));
      const Eigen::Isometry3d pcl_T(gicp.getFinalTransformation().cast<double>());
      e_start.push_back((truth.inverse() * start).translation().norm());
      e_own.push_back((truth.inverse() * own.T).translation().norm());
      e_pcl.push_back((truth.inverse() * pcl_T).translation().norm());
    }
    // The map, from the ground-truth motion (the stage's own pipeline).
    const Eigen::Isometry3d motion =
        i == 0 ? Eigen::Isometry3d::Identity() : lidar_pose(i - 1).inverse() * lidar_pose(i);
    refiner.process(raw.data(), raw.size() / 4, 4, motion, 1.0);
  }
  const double k = frames;
  std::printf("%s, frames %d..%d, 1 thread, medians [ms]\n", seq.c_str(), first,
              first + frames - 1);
  std::printf(
      "downsample %.0f points at %.1f m  refine::VoxelDownsampler %.2f (%.0f points)  "
      "pcl::VoxelGrid %.2f (%.0f points)\n",
      points / k, o.scan_voxel, median(t_ds_own), own_points / k, median(t_ds_pcl), pcl_points / k);
  std::printf(
      "map search, %d queries a frame  voxel hash %.3f (%.0f%% found a plane)  "
      "KdTreeFLANN over %.0f plane centres: build %.2f + queries %.3f (%.0f%% within 1 m)\n",
      queries / frames, median(t_hash), 100.0 * hash_hits / queries, map_planes / k,
      median(t_tree_build), median(t_tree_query), 100.0 * tree_hits / queries);
  std::printf(
      "registration from 0.3 m / 1 deg off (median start error %.3f m)  refine %.2f "
      "(error %.4f m)  pcl::GICP to the plane centres %.2f (error %.4f m)\n",
      median(e_start), median(t_reg_own), median(e_own), median(t_reg_pcl), median(e_pcl));
  return 0;
}
