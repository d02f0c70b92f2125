// KITTI scan/calib/times readers and KITTI/TUM trajectory files: round trips and the errors
// that must name the file, the line and the problem.
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <catch2/catch.hpp>

#include "common/kitti_io.hpp"
#include "common/pose_io.hpp"
#include "dslo/error.hpp"
#include "tmp_dir.hpp"

using dslo::test::TempDir;
using dslo::test::write_text;
using namespace dslo::tools;

namespace {
Pose some_pose(double angle, double x) {
  Pose T = Pose::Identity();
  T.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(angle, Eigen::Vector3d(0.2, 1.0, -0.1).normalized()).toRotationMatrix();
  T.topRightCorner<3, 1>() = Eigen::Vector3d(x, -0.5 * x, 2.0 * x + 1.0);
  return T;
}
}  // namespace

TEST_CASE("KITTI and TUM trajectories round-trip", "[tools][io]") {
  TempDir dir("poses");
  PoseList poses = {Pose::Identity(), some_pose(0.3, 1.5), some_pose(-2.0, -40.25)};
  const std::vector<double> stamps = {0.0, 0.103, 0.2071};
  for (auto format : {PoseFormat::kKitti, PoseFormat::kTum}) {
    const std::string path = dir / (format == PoseFormat::kKitti ? "k.txt" : "t.txt");
    write_trajectory(path, format, poses, stamps);
    const Trajectory back = read_trajectory(path);
    REQUIRE(back.poses.size() == poses.size());
    for (std::size_t i = 0; i < poses.size(); ++i) {
      CHECK(dslo::test::max_abs_diff(back.poses[i], poses[i]) < 1e-8);
    }
    if (format == PoseFormat::kTum) {
      REQUIRE(back.timestamps.size() == 3);
      CHECK(back.timestamps[2] == Approx(0.2071).margin(1e-6));
    } else {
      CHECK(back.timestamps.empty());
    }
  }
  CHECK(parse_pose_format("tum") == PoseFormat::kTum);
  CHECK_THROWS_WITH(parse_pose_format("csv"), Catch::Contains("unknown pose format 'csv'"));
}

TEST_CASE("malformed pose files name the file and line", "[tools][io]") {
  TempDir dir("badposes");
  const std::string one = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  write_text(dir / "a.txt", one + one + "1 0 0 0 0 1 0 0 0 0 1\n");
  CHECK_THROWS_WITH(read_trajectory(dir / "a.txt"),
                    Catch::Contains("a.txt:3: malformed pose line: 11 numbers, expected 12"));
  write_text(dir / "b.txt", one + "1 0 0 0 0 1 0 0 x 0 1 0\n");
  CHECK_THROWS_WITH(read_trajectory(dir / "b.txt"),
                    Catch::Contains("b.txt:2: malformed pose line: 'x' is not a finite number"));
  write_text(dir / "c.txt", "1 2 3\n");
  CHECK_THROWS_WITH(read_trajectory(dir / "c.txt"), Catch::Contains("c.txt:1:"));
  CHECK_THROWS_WITH(read_trajectory(dir / "missing.txt"),
                    Catch::Contains("missing.txt: cannot open pose file"));
}

TEST_CASE("velodyne scans: round trip and size check", "[tools][io]") {
  TempDir dir("bin");
  const std::vector<float> points = {1, 2, 3, 0.5f, -4, 5.5f, 6, 0.25f};
  write_velodyne_bin(dir / "000000.bin", points);
  std::vector<float> back;
  read_velodyne_bin(dir / "000000.bin", back);
  CHECK(back == points);
  write_text(dir / "000001.bin", std::string(20, 'x'));  // 20 bytes: not a whole point
  CHECK_THROWS_WITH(read_velodyne_bin(dir / "000001.bin", back),
                    Catch::Contains("000001.bin: bad velodyne scan size 20 bytes"));
  CHECK_THROWS_WITH(read_velodyne_bin(dir / "nope.bin", back), Catch::Contains("nope.bin"));
}

TEST_CASE("calib.txt Tr: parse, round trip and errors", "[tools][io]") {
  TempDir dir("calib");
  Eigen::Isometry3d Tr = Eigen::Isometry3d::Identity();
  Tr.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;  // Velodyne (x fwd, y left, z up) -> camera
  Tr.translation() = Eigen::Vector3d(-0.004, -0.076, -0.27);
  write_calib(dir / "calib.txt", Tr);
  CHECK(dslo::test::max_abs_diff(read_calib_tr(dir / "calib.txt").matrix(), Tr.matrix()) < 1e-12);

  write_text(dir / "none.txt", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n");
  CHECK_THROWS_WITH(read_calib_tr(dir / "none.txt"), Catch::Contains("none.txt: no 'Tr:' line"));
  write_text(dir / "short.txt", "P0: 1\nTr: 1 0 0 0 0 1 0 0 0 0 1\n");
  CHECK_THROWS_WITH(read_calib_tr(dir / "short.txt"),
                    Catch::Contains("short.txt:2: malformed Tr line: 11 numbers"));
  write_text(dir / "word.txt", "Tr: 1 0 0 0 0 1 0 0 0 0 one 0\n");
  CHECK_THROWS_WITH(read_calib_tr(dir / "word.txt"),
                    Catch::Contains("word.txt:1: malformed Tr line: 'one'"));
  // Finite as a double, infinite as the float32 libdslo computes in (issue 10, defect 6).
  write_text(dir / "huge.txt", "Tr: 1 0 0 1e300 0 1 0 0 0 0 1 0\n");
  CHECK_THROWS_WITH(
      read_calib_tr(dir / "huge.txt"),
      Catch::Contains("huge.txt:1: malformed Tr line: '1e300' is beyond the float32"));
  write_text(dir / "skew.txt", "Tr: 1 0 0 0 0 2 0 0 0 0 1 0\n");
  CHECK_THROWS_WITH(read_calib_tr(dir / "skew.txt"), Catch::Contains("not a rotation"));
  CHECK_THROWS_WITH(read_calib_tr(dir / "absent.txt"),
                    Catch::Contains("absent.txt: cannot open calibration file"));
}

TEST_CASE("times.txt parse and errors", "[tools][io]") {
  TempDir dir("times");
  write_times(dir / "times.txt", {0.0, 0.1036, 0.2071});
  const auto t = read_times(dir / "times.txt");
  REQUIRE(t.size() == 3);
  CHECK(t[1] == Approx(0.1036));
  write_text(dir / "bad.txt", "0.0\n0.1 0.2\n");
  CHECK_THROWS_WITH(read_times(dir / "bad.txt"), Catch::Contains("bad.txt:2: malformed times"));
}

TEST_CASE("sequence folders: the checks and their messages", "[tools][io]") {
  TempDir dir("seq");
  CHECK_THROWS_WITH(open_kitti_sequence(dir / "absent"),
                    Catch::Contains("absent: no such sequence folder"));
  const std::string seq = dir / "07";
  std::filesystem::create_directories(seq);
  CHECK_THROWS_WITH(open_kitti_sequence(seq), Catch::Contains("missing velodyne/ folder"));
  std::filesystem::create_directories(seq + "/velodyne");
  CHECK_THROWS_WITH(open_kitti_sequence(seq), Catch::Contains("no scans (*.bin) found"));
  write_velodyne_bin(seq + "/velodyne/000001.bin", {1, 2, 3, 4});
  write_velodyne_bin(seq + "/velodyne/000000.bin", {1, 2, 3, 4});
  CHECK_THROWS_WITH(open_kitti_sequence(seq), Catch::Contains("calib.txt: cannot open"));
  write_calib(seq + "/calib.txt", Eigen::Isometry3d::Identity());
  write_times(seq + "/times.txt", {0.0});
  CHECK_THROWS_WITH(open_kitti_sequence(seq), Catch::Contains("1 timestamps for 2 scans"));
  write_times(seq + "/times.txt", {0.0, 0.1});
  const KittiSequence s = open_kitti_sequence(seq);
  REQUIRE(s.scan_paths.size() == 2);
  CHECK(s.scan_paths[0].find("000000.bin") != std::string::npos);  // sorted by number
  CHECK(s.calib_path == seq + "/calib.txt");

  CHECK(find_ground_truth(seq).empty());
  std::filesystem::create_directories(dir / "poses");
  write_text(dir / "poses/07.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  CHECK(find_ground_truth(seq + "/") == std::filesystem::path(dir / "poses/07.txt").string());
  write_text(seq + "/poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  CHECK(find_ground_truth(seq) == std::filesystem::path(seq + "/poses.txt").string());
}

TEST_CASE("sequence folders: gaps in the numbering and stray names are refused", "[tools][io]") {
  // Issue 10, defect 7: timestamps and ground truth are matched to scans by position, so one
  // missing file shifted every later frame (RPE 0.50 m on a sequence with one file missing).
  TempDir dir("numbering");
  const std::string seq = dir / "00";
  std::filesystem::create_directories(seq + "/velodyne");
  write_calib(seq + "/calib.txt", Eigen::Isometry3d::Identity());
  auto scan = [&](const std::string& name) {
    write_velodyne_bin(seq + "/velodyne/" + name, {1, 2, 3, 4});
  };
  for (const char* name : {"000000.bin", "000001.bin", "000003.bin", "000004.bin", "000007.bin"})
    scan(name);
  CHECK_THROWS_WITH(open_kitti_sequence(seq),
                    Catch::Contains("the scan numbering has 2 gap(s), 3 scan(s) missing (the "
                                    "first: 000002.bin)"));
  scan("000002.bin");
  scan("000005.bin");
  scan("000006.bin");
  CHECK(open_kitti_sequence(seq).scan_paths.size() == 8);
  // Any width, sorted by number, not by name: 8.bin .. 10.bin follow 000007.bin.
  scan("8.bin");
  scan("9.bin");
  scan("10.bin");
  const KittiSequence s = open_kitti_sequence(seq);
  REQUIRE(s.scan_paths.size() == 11);
  CHECK(s.scan_paths[10].find("/10.bin") != std::string::npos);
  scan("0010.bin");
  CHECK_THROWS_WITH(open_kitti_sequence(seq),
                    Catch::Contains("two files for scan 10: 0010.bin and 10.bin"));
  std::filesystem::remove(seq + "/velodyne/0010.bin");
  scan("000003 (copy).bin");
  scan("notes.bin");
  write_text(seq + "/velodyne/README.txt", "not a scan, and not *.bin: ignored\n");
  CHECK_THROWS_WITH(open_kitti_sequence(seq),
                    Catch::Contains("2 *.bin file(s) not named by a scan number (NNNNNN.bin): "
                                    "000003 (copy).bin, notes.bin"));
  std::filesystem::remove(seq + "/velodyne/000003 (copy).bin");
  std::filesystem::remove(seq + "/velodyne/notes.bin");
  std::filesystem::remove(seq + "/velodyne/000000.bin");
  CHECK_THROWS_WITH(open_kitti_sequence(seq), Catch::Contains("(the first: 000000.bin)"));
}
