// Issue 13: the inputs dslo_run takes besides a KITTI .bin sequence (plain folders, .pcd and
// .ply names, optional calib.txt), the sensor-to-body transform of the command line, and
// dslo_eval's pairing of TUM trajectories by timestamp.
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <catch2/catch.hpp>

#include "common/kitti_io.hpp"
#include "common/pose_io.hpp"
#include "common/scan_sequence.hpp"
#include "common/scan_writers.hpp"
#include "tmp_dir.hpp"

using dslo::test::TempDir;
using dslo::test::write_text;
using namespace dslo::tools;

namespace {
std::vector<std::string> names(const ScanSequence& seq) {
  std::vector<std::string> out;
  for (const auto& p : seq.scan_paths) out.push_back(std::filesystem::path(p).filename().string());
  return out;
}
}  // namespace

TEST_CASE("natural order: digit runs by value", "[tools][io][scans]") {
  CHECK(natural_less("2.pcd", "10.pcd"));
  CHECK_FALSE(natural_less("10.pcd", "2.pcd"));
  CHECK(natural_less("scan_9.ply", "scan_10.ply"));
  CHECK(natural_less("a.bin", "b.bin"));
  CHECK(natural_less("1.pcd", "01.pcd"));  // equal values: the shorter run first, a total order
  CHECK_FALSE(natural_less("01.pcd", "1.pcd"));
  CHECK_FALSE(natural_less("7.pcd", "7.pcd"));
  // Timestamps as names (ROS bag exports): the integer part, then the fraction.
  CHECK(natural_less("1563920300.99.pcd", "1563920301.05.pcd"));
  CHECK(natural_less("99999999999999999999999.bin", "100000000000000000000000.bin"));
}

TEST_CASE("scan sequences: plain folders of any format, in natural order", "[tools][io][scans]") {
  TempDir dir("plain");
  const std::string seq = dir / "scans";
  std::filesystem::create_directories(seq);
  CHECK_THROWS_WITH(open_scan_sequence(dir / "absent"),
                    Catch::Contains("absent: no such sequence folder"));
  CHECK_THROWS_WITH(open_scan_sequence(seq),
                    Catch::Contains("scans: no scans: no velodyne/ folder (KITTI layout), and no "
                                    "*.bin, *.pcd or *.ply files in the folder itself"));
  const std::vector<float> point = {1, 2, 3, 4};
  for (const char* name : {"10.pcd", "2.pcd", "1.PCD"}) write_pcd(seq + "/" + name, point);
  write_text(seq + "/notes.txt", "ignored: not a scan\n");
  const ScanSequence s = open_scan_sequence(seq);
  CHECK_FALSE(s.kitti_layout);
  CHECK(s.format == ScanFormat::kPcd);
  CHECK(s.scan_dir == seq);
  CHECK(names(s) == std::vector<std::string>{"1.PCD", "2.pcd", "10.pcd"});
  CHECK(s.calib_path.empty());  // no calib.txt: identity, and the tool says so
  CHECK(s.T_cam_lidar.matrix() == Eigen::Matrix4d::Identity());
  CHECK(s.timestamps.empty());

  write_times(seq + "/times.txt", {0.0, 0.1});
  CHECK_THROWS_WITH(open_scan_sequence(seq),
                    Catch::Contains("times.txt: 2 timestamps for 3 scans"));
  write_times(seq + "/times.txt", {0.0, 0.1, 0.2});
  Eigen::Isometry3d Tr = Eigen::Isometry3d::Identity();
  Tr.translation() = Eigen::Vector3d(0.1, 0.2, 0.3);
  write_calib(seq + "/calib.txt", Tr);
  const ScanSequence with_calib = open_scan_sequence(seq);
  CHECK(with_calib.calib_path == seq + "/calib.txt");
  CHECK(with_calib.T_cam_lidar.translation().isApprox(Tr.translation()));
  CHECK(with_calib.timestamps.size() == 3);

  write_velodyne_bin(seq + "/000000.bin", point);
  write_ply(seq + "/a.ply", point);
  CHECK_THROWS_WITH(open_scan_sequence(seq),
                    Catch::Contains("scans: scans of more than one format: 1 .bin (000000.bin), "
                                    "3 .pcd (1.PCD), 1 .ply (a.ply); a sequence is one format"));
}

TEST_CASE("scan sequences: the KITTI layout in any format keeps its numbering rules",
          "[tools][io][scans]") {
  TempDir dir("kitti_ply");
  const std::string seq = dir / "05";
  std::filesystem::create_directories(seq + "/velodyne");
  CHECK_THROWS_WITH(open_scan_sequence(seq),
                    Catch::Contains("velodyne: no scans (*.bin, *.pcd or *.ply) found"));
  const std::vector<float> point = {1, 2, 3, 4};
  write_ply(seq + "/velodyne/000000.ply", point);
  write_ply(seq + "/velodyne/000002.ply", point);
  write_pcd(seq + "/000000.pcd", point);  // beside velodyne/: not a scan of this layout
  CHECK_THROWS_WITH(open_scan_sequence(seq), Catch::Contains("(the first: 000001.ply)"));
  write_ply(seq + "/velodyne/000001.ply", point);
  const ScanSequence s = open_scan_sequence(seq);
  CHECK(s.kitti_layout);
  CHECK(s.format == ScanFormat::kPly);
  CHECK(names(s) == std::vector<std::string>{"000000.ply", "000001.ply", "000002.ply"});
  write_ply(seq + "/velodyne/first.ply", point);
  CHECK_THROWS_WITH(open_scan_sequence(seq),
                    Catch::Contains("1 *.ply file(s) not named by a scan number (NNNNNN.ply)"));
}

TEST_CASE("sensor-to-body transforms: 12 numbers, 7 numbers, identity, flu", "[tools][io][calib]") {
  const Eigen::Isometry3d T12 =
      parse_sensor_to_body("0 -1 0 0.1  0 0 -1 0.2  1 0 0 0.3");  // KITTI's axes, offsets
  CHECK(T12.translation().isApprox(Eigen::Vector3d(0.1, 0.2, 0.3)));
  const Eigen::Isometry3d flu = parse_sensor_to_body("flu");
  // A FLU sensor's forward is camera 0's z, its left camera -x, its up camera -y.
  CHECK((flu * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(0, 0, 1)));
  CHECK((flu * Eigen::Vector3d(0, 1, 0)).isApprox(Eigen::Vector3d(-1, 0, 0)));
  CHECK((flu * Eigen::Vector3d(0, 0, 1)).isApprox(Eigen::Vector3d(0, -1, 0)));
  CHECK(flu.linear().isApprox(T12.linear()));
  // The same rotation as a quaternion (x, y, z, w order after the translation), commas allowed.
  const Eigen::Quaterniond q(flu.linear());
  const std::string seven = "0.1,0.2,0.3," + std::to_string(q.x()) + "," + std::to_string(q.y()) +
                            "," + std::to_string(q.z()) + "," + std::to_string(q.w());
  const Eigen::Isometry3d T7 = parse_sensor_to_body(seven);
  CHECK(dslo::test::max_abs_diff(T7.matrix(), T12.matrix()) < 1e-5);  // not isApprox: GCC 12
  CHECK(parse_sensor_to_body("identity").matrix() == Eigen::Matrix4d::Identity());

  CHECK_THROWS_WITH(parse_sensor_to_body("1 2 3"),
                    Catch::Contains("3 numbers; expected 12 (3x4 row-major, like KITTI's Tr), 7"));
  CHECK_THROWS_WITH(parse_sensor_to_body("1 0 0 0 0 1 0 0 0 0 x 0"),
                    Catch::Contains("'x' is not a finite float32 number"));
  CHECK_THROWS_WITH(parse_sensor_to_body("1 0 0 0 0 1 0 0 0 0 -1 0"),  // a mirror
                    Catch::Contains("the 3x3 part is not a rotation"));
  CHECK_THROWS_WITH(parse_sensor_to_body("0 0 0 0 0 0 0"), Catch::Contains("zero quaternion"));
  CHECK_THROWS_WITH(parse_sensor_to_body("1 0 0 1e39 0 1 0 0 0 0 1 0"),
                    Catch::Contains("'1e39' is not a finite float32 number"));
}

TEST_CASE("timestamp association: part of a sequence against all of it", "[tools][io][eval]") {
  const std::vector<double> gt = {0.0, 0.1, 0.2, 0.3, 0.4, 0.5};
  CHECK(associate_by_timestamp({0.2, 0.3, 0.4}, gt, 0.01) == std::vector<std::size_t>{2, 3, 4});
  // A denser ground truth (100 Hz against 10 Hz): the nearest in time.
  std::vector<double> dense;
  for (int i = 0; i <= 100; ++i) dense.push_back(0.01 * i + 0.002);
  CHECK(associate_by_timestamp({0.0, 0.5, 1.0}, dense, 0.005) ==
        std::vector<std::size_t>{0, 50, 100});
  CHECK_THROWS_WITH(associate_by_timestamp({0.3, 0.62}, gt, 0.01),
                    Catch::Contains("estimate pose 1 (t = 0.620000 s) has no ground-truth pose "
                                    "within 0.010000 s (the nearest: t = 0.500000 s)"));
  CHECK_THROWS_WITH(associate_by_timestamp({0.2, 0.21}, gt, 0.05),
                    Catch::Contains("estimate poses 0 and 1 match the same ground-truth pose"));
  CHECK_THROWS_WITH(associate_by_timestamp({0.2}, {0.0, 0.2, 0.1}, 0.01),
                    Catch::Contains("ground-truth timestamps go back at pose 2"));
}
