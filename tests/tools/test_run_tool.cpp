// dslo_run end to end: its pose file equals what dslo::Odometry gives on the same sequence
// (the tool reads the scans, the calibration and the timestamps as the library expects).
#include <cstdlib>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "common/kitti_io.hpp"
#include "common/pose_io.hpp"
#include "dslo/model.hpp"
#include "dslo/odometry.hpp"
#include "synth/synth.hpp"
#include "tmp_dir.hpp"

using namespace dslo::tools;

TEST_CASE("dslo_run writes the poses dslo::Odometry computes", "[tools][run]") {
  const std::string weights = std::string(DSLO_TEST_DATA_DIR) + "/golden_small_weights.safetensors";
  dslo::test::TempDir dir("run");
  SynthOptions options;
  options.frames = 5;
  options.columns = 360;
  const std::string seq_dir = dir / "seq";
  write_synthetic_sequence(seq_dir, options);

  // The library directly, on the files as the tool reads them.
  const KittiSequence seq = open_kitti_sequence(seq_dir);
  const auto model = dslo::Model::load(weights);
  dslo::OdometryOptions options_as_the_tool;
  options_as_the_tool.refine.enabled = true;  // dslo_run refines by default (the library not)
  dslo::Odometry odometry(model, seq.T_cam_lidar, options_as_the_tool);
  PoseList expected;
  std::vector<float> scan;
  for (std::size_t i = 0; i < seq.scan_paths.size(); ++i) {
    read_velodyne_bin(seq.scan_paths[i], scan);
    const dslo::FrameResult r = odometry.push(scan.data(), scan.size() / 4, 4, seq.timestamps[i]);
    REQUIRE((r.ok() || r.status == dslo::FrameStatus::kFirstFrame));
    expected.push_back(r.T_world_cur.matrix());
  }

  // The tool, as a user runs it.
  const std::string out = dir / "est.txt";
  const std::string command = std::string("\"") + DSLO_RUN_EXE + "\" \"" + seq_dir +
                              "\" --weights \"" + weights + "\" --out \"" + out +
                              "\" --quiet > \"" + (dir / "log.txt") + "\" 2>&1";
  REQUIRE(std::system(command.c_str()) == 0);
  const PoseList written = read_trajectory(out).poses;
  REQUIRE(written.size() == expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    // %.9e in the file: 10 significant digits.
    const double scale = 1 + dslo::test::max_abs_diff(expected[i], Pose::Zero());
    CHECK(dslo::test::max_abs_diff(written[i], expected[i]) < 1e-8 * scale);
  }
  CHECK(dslo::test::max_abs_diff(written[0], Pose::Identity()) == 0);
}
