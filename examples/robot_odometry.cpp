// robot_odometry: libdslo inside a robot stack, the way a ROS 2 node uses it (docs/ros2.md),
// without ROS. Built against the installed package (examples/CMakeLists.txt).
//
//   robot_odometry SEQUENCE_DIR [--model FILE] [--lidar-height H] [--no-deskew]
//
// SEQUENCE_DIR is a KITTI-layout folder (velodyne/NNNNNN.bin, times.txt optional), such as one
// written by dslo_synth. Each scan is packed into a PointCloud2-like message with the Velodyne
// ROS driver's point layout, pushed into dslo::Odometry, and the result "published" as the
// transform odom -> base_link (REP 105; REP 103 axes: x forward, y left, z up).
#include <dslo/dslo.hpp>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace {

// ---- The parts of sensor_msgs/msg/PointCloud2 an odometry reads ------------------------------
struct PointField {
  std::string name;
  std::uint32_t offset = 0;
  std::uint8_t datatype = 0;
};
constexpr std::uint8_t kUint16 = 4, kFloat32 = 7;  // sensor_msgs/msg/PointField constants

struct PointCloud2 {
  double stamp = 0;                                     ///< header.stamp [s]: sec + nanosec * 1e-9
  std::uint32_t width = 0, height = 1, point_step = 0;  ///< dense rows: row_step = width * step
  std::vector<PointField> fields;
  std::vector<std::uint8_t> data;
};

const PointField* find_field(const PointCloud2& msg, const char* name) {
  for (const auto& f : msg.fields)
    if (f.name == name && f.datatype == kFloat32) return &f;
  return nullptr;
}

/// Pushes one message. In place (no copy) when x, y, z are adjacent float32 fields at the start
/// of a point whose size is a whole number of floats: the layout of the Velodyne, Ouster and
/// Hesai drivers. Otherwise x, y, z are copied into `scratch` (kept between calls).
dslo::FrameResult push_message(dslo::Odometry& odometry, const PointCloud2& msg,
                               std::vector<float>& scratch) {
  const std::size_t n = static_cast<std::size_t>(msg.width) * msg.height;
  const PointField* x = find_field(msg, "x");
  const PointField* y = find_field(msg, "y");
  const PointField* z = find_field(msg, "z");
  if (x == nullptr || y == nullptr || z == nullptr)
    return odometry.push(nullptr, 0, 3, msg.stamp);  // FrameStatus::kEmptyFrame, never a throw
  if (x->offset == 0 && y->offset == 4 && z->offset == 8 && msg.point_step % 4 == 0) {
    // The message buffer is float-aligned (it comes from operator new, as ROS's does).
    const auto* points = reinterpret_cast<const float*>(msg.data.data());
    return odometry.push(points, n, msg.point_step / 4, msg.stamp);
  }
  const PointField* xyz[3] = {x, y, z};
  scratch.resize(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t k = 0; k < 3; ++k)
      std::memcpy(&scratch[3 * i + k], &msg.data[i * msg.point_step + xyz[k]->offset],
                  sizeof(float));
  return odometry.push(scratch.data(), n, 3, msg.stamp);
}

/// A KITTI scan (x, y, z, intensity) as the Velodyne driver publishes it: x y z at 0, 4, 8,
/// intensity at 16, ring (uint16) at 20, time at 24; 32 bytes a point.
PointCloud2 velodyne_message(const std::vector<float>& xyzi, double stamp) {
  PointCloud2 msg;
  msg.stamp = stamp;
  msg.width = static_cast<std::uint32_t>(xyzi.size() / 4);
  msg.point_step = 32;
  msg.fields = {{"x", 0, kFloat32},          {"y", 4, kFloat32},    {"z", 8, kFloat32},
                {"intensity", 16, kFloat32}, {"ring", 20, kUint16}, {"time", 24, kFloat32}};
  msg.data.assign(static_cast<std::size_t>(msg.width) * msg.point_step, 0);
  for (std::size_t i = 0; i < msg.width; ++i) {
    std::memcpy(&msg.data[i * msg.point_step], &xyzi[4 * i], 3 * sizeof(float));
    std::memcpy(&msg.data[i * msg.point_step + 16], &xyzi[4 * i + 3], sizeof(float));
  }
  return msg;
}

// ---- Frames -----------------------------------------------------------------------------------
// The model was trained on KITTI: points in camera 0's axes (x right, y down, z forward), with
// the origin 1.65 m above the road (its ground removal keeps y <= 1.1 m). The stream's poses are
// those of this "network frame" N. A robot gives T_cam_lidar = T_N_lidar = T_N_base * T_base_lidar
// and turns each pose back into base_link: T_odom_base = T_base_N * T_world_cur * T_N_base.
constexpr double kKittiCameraHeight = 1.65;  // [m] above the road
constexpr double kPi = 3.14159265358979323846;

struct Frames {
  Eigen::Isometry3d T_base_net = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_net_lidar = Eigen::Isometry3d::Identity();  ///< Odometry's T_cam_lidar
};

/// base_link on the ground, x forward, y left, z up; T_base_lidar from the robot's description.
Frames make_frames(const Eigen::Isometry3d& T_base_lidar) {
  Frames f;
  // Columns: camera x (right) = -y, camera y (down) = -z, camera z (forward) = +x of base_link.
  f.T_base_net.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  f.T_base_net.translation() = Eigen::Vector3d(0, 0, kKittiCameraHeight);
  f.T_net_lidar = f.T_base_net.inverse() * T_base_lidar;
  return f;
}

/// odom -> base_link: odom is base_link at the stream's first frame.
Eigen::Isometry3d odom_to_base(const Frames& f, const Eigen::Isometry3d& T_world_cur) {
  return f.T_base_net * T_world_cur * f.T_base_net.inverse();
}

// ---- Input: a KITTI-layout folder -------------------------------------------------------------
bool read_bin(const std::string& path, std::vector<float>& xyzi) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return false;
  xyzi.resize(static_cast<std::size_t>(in.tellg()) / sizeof(float));
  in.seekg(0);
  return static_cast<bool>(in.read(reinterpret_cast<char*>(xyzi.data()),
                                   static_cast<std::streamsize>(xyzi.size() * sizeof(float))));
}

std::string scan_path(const std::string& dir, int i) {
  char name[32];
  std::snprintf(name, sizeof name, "/velodyne/%06d.bin", i);
  return dir + name;
}

}  // namespace

int main(int argc, char** argv) {
  std::string sequence, model_path = DSLO_DEFAULT_MODEL;
  double lidar_height = 1.73;  // [m] KITTI's Velodyne
  bool deskew = true;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--model" && i + 1 < argc) {
      model_path = argv[++i];
    } else if (arg == "--lidar-height" && i + 1 < argc) {
      lidar_height = std::stod(argv[++i]);
    } else if (arg == "--no-deskew") {
      deskew = false;  // scans that are instantaneous already (simulated, motion-compensated)
    } else if (sequence.empty() && arg[0] != '-') {
      sequence = arg;
    } else {
      std::fprintf(stderr,
                   "usage: robot_odometry SEQUENCE_DIR [--model FILE] [--lidar-height H] "
                   "[--no-deskew]\n");
      return 2;
    }
  }
  if (sequence.empty()) return 2;

  // The LiDAR on the robot: REP 103 axes, lidar_height above base_link (from TF or the URDF).
  Eigen::Isometry3d T_base_lidar = Eigen::Isometry3d::Identity();
  T_base_lidar.translation() = Eigen::Vector3d(0, 0, lidar_height);
  const Frames frames = make_frames(T_base_lidar);

  try {
    const auto model = dslo::Model::load(model_path);  // once; shared by every stream
    dslo::OdometryOptions options;
    options.refine.enabled = true;  // scan-to-map refinement after the network (as dslo_run)
    options.refine.deskew = deskew;
    dslo::Odometry odometry(model, frames.T_net_lidar, options);

    std::ifstream times(sequence + "/times.txt");
    std::vector<float> xyzi, scratch;
    int frames_run = 0, estimated = 0;
    for (int i = 0; read_bin(scan_path(sequence, i), xyzi); ++i) {
      double stamp = 0.1 * i;
      if (times) times >> stamp;
      // In a node: the subscription callback, with the message as it came.
      const PointCloud2 msg = velodyne_message(xyzi, stamp);
      const dslo::FrameResult r = push_message(odometry, msg, scratch);
      ++frames_run;
      estimated += r.ok();
      // In a node: a geometry_msgs/TransformStamped odom -> base_link on /tf and a
      // nav_msgs/Odometry, both stamped with the scan's stamp.
      const Eigen::Isometry3d T = odom_to_base(frames, r.T_world_cur);
      const Eigen::Vector3d t = T.translation();
      const double yaw = std::atan2(T.linear()(1, 0), T.linear()(0, 0));
      std::printf("t %.3f  odom->base_link  x %8.3f  y %8.3f  z %7.3f  yaw %7.2f deg  %s\n", stamp,
                  t.x(), t.y(), t.z(), yaw * 180 / kPi, dslo::to_string(r.status));
    }
    std::printf("%d frames, %d estimated (libdslo %s, model %s)\n", frames_run, estimated,
                DSLO_VERSION_STRING, model_path.c_str());
    return frames_run > 1 && estimated == frames_run - 1 ? 0 : 1;
  } catch (const dslo::Error& e) {  // loading the model, or a T_cam_lidar the library refuses
    std::fprintf(stderr, "robot_odometry: %s\n", e.what());
    return 1;
  }
}
