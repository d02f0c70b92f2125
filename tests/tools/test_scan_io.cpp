// Reading .bin, .pcd and .ply scans (scan_io). Built twice: against the tools' reader (PCL where
// it was found: DSLO_TEST_WITH_PCL 1) and with scan_io.cpp compiled without PCL (0), where
// .pcd and .ply must be refused with a message saying why.
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "common/kitti_io.hpp"
#include "common/scan_io.hpp"
#include "common/scan_writers.hpp"
#include "tmp_dir.hpp"

using dslo::test::TempDir;
using dslo::test::write_text;
using namespace dslo::tools;

namespace {
const std::vector<float> kPoints = {1.5f,   -2.25f, 3.0f, 0.5f, -40.0f, 5.5f,
                                    6.125f, 0.25f,  0.0f, 0.0f, 1e3f,   1.0f};
}

TEST_CASE("scan files: .bin always", "[tools][io][scans]") {
  TempDir dir("scan_bin");
  write_velodyne_bin(dir / "0.bin", kPoints);
  std::vector<float> back;
  CHECK(can_read(ScanFormat::kBin));
  read_scan(dir / "0.bin", ScanFormat::kBin, back);
  CHECK(back == kPoints);
}

#if DSLO_TEST_WITH_PCL

TEST_CASE("scan files: .pcd and .ply through PCL, the same floats as .bin", "[tools][io][scans]") {
  TempDir dir("scan_pcl");
  std::vector<float> back;
  write_pcd(dir / "a.pcd", kPoints);
  read_scan(dir / "a.pcd", ScanFormat::kPcd, back);
  CHECK(back == kPoints);
  write_ply(dir / "a.ply", kPoints);
  read_scan(dir / "a.ply", ScanFormat::kPly, back);
  CHECK(back == kPoints);

  // What other tools write: ASCII, doubles, no intensity (0), an organized cloud with NaNs
  // (kept: Odometry::push drops them), extra fields in any order.
  write_text(dir / "ascii.pcd",
             "# from a ROS driver\nVERSION 0.7\nFIELDS ring intensity z y x t\n"
             "SIZE 2 4 8 8 8 4\nTYPE U F F F F U\nCOUNT 1 1 1 1 1 1\nWIDTH 2\nHEIGHT 2\n"
             "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n"
             "1 7 3 2 1 0\n2 8 6 5 4 0\n3 9 nan nan nan 0\n4 10 12 11 10 0\n");
  read_scan(dir / "ascii.pcd", ScanFormat::kPcd, back);
  REQUIRE(back.size() == 16);
  CHECK(std::vector<float>(back.begin(), back.begin() + 8) ==
        std::vector<float>{1, 2, 3, 7, 4, 5, 6, 8});
  CHECK(std::isnan(back[8]));
  CHECK(std::vector<float>(back.begin() + 12, back.end()) == std::vector<float>{10, 11, 12, 10});
  write_text(dir / "xyz.ply",
             "ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\n"
             "property double z\nend_header\n1 2 3\n4 5 6\n");
  read_scan(dir / "xyz.ply", ScanFormat::kPly, back);
  CHECK(back == std::vector<float>{1, 2, 3, 0, 4, 5, 6, 0});

  // The errors name the file and the problem (and never crash PCL's reader: a header without
  // FIELDS made PCL 1.13's PCDReader segfault).
  write_text(dir / "empty.pcd", "");
  CHECK_THROWS_WITH(read_scan(dir / "empty.pcd", ScanFormat::kPcd, back),
                    Catch::Contains("empty.pcd: unreadable PCD file: no PCD header"));
  write_text(dir / "text.pcd", "not a point cloud\n");
  CHECK_THROWS_WITH(read_scan(dir / "text.pcd", ScanFormat::kPcd, back),
                    Catch::Contains("text.pcd: unreadable PCD file: no PCD header"));
  write_text(dir / "nodata.pcd", "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n");
  CHECK_THROWS_WITH(read_scan(dir / "nodata.pcd", ScanFormat::kPcd, back),
                    Catch::Contains("nodata.pcd: unreadable PCD file: its header has no DATA"));
  write_text(dir / "short.pcd",
             "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
             "DATA ascii\n1 2 3\n");
  CHECK_THROWS_WITH(read_scan(dir / "short.pcd", ScanFormat::kPcd, back),
                    Catch::Contains("short.pcd: unreadable PCD file (PCL's reader refused it)"));
  write_text(dir / "noxyz.pcd",
             "FIELDS a b\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
             "DATA ascii\n1 2\n");
  CHECK_THROWS_WITH(read_scan(dir / "noxyz.pcd", ScanFormat::kPcd, back),
                    Catch::Contains("noxyz.pcd: PCD file without numeric x, y and z fields "
                                    "(fields: a b)"));
  write_text(dir / "bad.ply",
             "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
             "end_header\n1\n");
  CHECK_THROWS_WITH(read_scan(dir / "bad.ply", ScanFormat::kPly, back),
                    Catch::Contains("bad.ply: unreadable PLY file"));
  CHECK_THROWS_WITH(read_scan(dir / "absent.ply", ScanFormat::kPly, back),
                    Catch::Contains("absent.ply: cannot open scan"));
}

#else

TEST_CASE("scan files: without PCL .pcd and .ply are refused, saying why", "[tools][io][scans]") {
  TempDir dir("scan_no_pcl");
  write_pcd(dir / "a.pcd", kPoints);
  std::vector<float> back;
  CHECK_FALSE(can_read(ScanFormat::kPcd));
  CHECK_FALSE(can_read(ScanFormat::kPly));
  CHECK_THROWS_WITH(read_scan(dir / "a.pcd", ScanFormat::kPcd, back),
                    Catch::Contains("a.pcd: built without PCL: .pcd scans need PCL's io library"));
  CHECK_THROWS_WITH(require_readable(ScanFormat::kPly, dir / "b.ply"),
                    Catch::Contains("b.ply: built without PCL: .ply scans need"));
}

#endif
