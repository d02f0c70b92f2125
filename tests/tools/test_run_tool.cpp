// dslo_run end to end: its pose file equals what dslo::Odometry gives on the same sequence
// (the tool reads the scans, the calibration and the timestamps as the library expects); the
// other inputs (.pcd, .ply, plain folders) give the same poses; the results folder.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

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

namespace {

/// Runs dslo_run with `arguments` (already quoted where needed); its output goes to `log`.
int run_tool(const std::string& arguments, const std::string& log) {
  const std::string command =
      std::string("\"") + DSLO_RUN_EXE + "\" " + arguments + " > \"" + log + "\" 2>&1";
  return std::system(command.c_str());
}

std::string quoted(const std::string& s) { return "\"" + s + "\""; }

std::string read_all(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream text;  // not istreambuf_iterator: GCC 12 warns of a null dereference in it
  text << in.rdbuf();
  return text.str();
}

}  // namespace

TEST_CASE("dslo_run: .pcd and .ply scans, plain folders, the same poses as .bin",
          "[tools][run][scans]") {
  const std::string weights = std::string(DSLO_TEST_DATA_DIR) + "/golden_small_weights.safetensors";
  dslo::test::TempDir dir("run_formats");
  SynthOptions options;
  options.frames = 4;
  options.columns = 360;
  write_synthetic_sequence(dir / "bin", options);
  const std::string common = " --weights " + quoted(weights) + " --quiet --out ";
  REQUIRE(run_tool(quoted(dir / "bin") + common + quoted(dir / "bin.txt"), dir / "bin.log") == 0);
  const std::string expected = read_all(dir / "bin.txt");
  REQUIRE(!expected.empty());

  // A plain folder of .bin files: the same scans, the same poses.
  write_synthetic_sequence(dir / "plain_bin", options, ScanFormat::kBin, true);
  REQUIRE(run_tool(quoted(dir / "plain_bin") + common + quoted(dir / "plain_bin.txt"),
                   dir / "plain_bin.log") == 0);
  CHECK(read_all(dir / "plain_bin.txt") == expected);
  CHECK(read_all(dir / "plain_bin.log").find("plain layout, .bin scans") != std::string::npos);
#if DSLO_TEST_WITH_PCL
  for (const auto& [name, format, plain] : {std::tuple{"pcd_plain", ScanFormat::kPcd, true},
                                            std::tuple{"ply_kitti", ScanFormat::kPly, false}}) {
    INFO(name);
    write_synthetic_sequence(dir / name, options, format, plain);
    REQUIRE(run_tool(quoted(dir / name) + common + quoted(dir / (std::string(name) + ".txt")),
                     dir / (std::string(name) + ".log")) == 0);
    CHECK(read_all(dir / (std::string(name) + ".txt")) == expected);  // byte for byte
  }
#endif
}

TEST_CASE("dslo_run --results: a folder a run with both pose formats, settings, metrics, latency",
          "[tools][run][results]") {
  const std::string weights = std::string(DSLO_TEST_DATA_DIR) + "/golden_small_weights.safetensors";
  dslo::test::TempDir dir("run_results");
  SynthOptions options;
  options.frames = 5;
  options.columns = 360;
  write_synthetic_sequence(dir / "07", options);
  const std::string root = dir / "results";
  const std::string args = quoted(dir / "07") + " --weights " + quoted(weights) +
                           " --quiet --first 1 --last 4 --threads 1 --results " + quoted(root);
  REQUIRE(run_tool(args + " --out " + quoted(dir / "est.txt"), dir / "log1.txt") == 0);
  REQUIRE(run_tool(args, dir / "log2.txt") == 0);  // a second run: a folder of its own

  std::vector<std::string> runs;
  for (const auto& entry : std::filesystem::directory_iterator(root))
    if (!entry.is_symlink()) runs.push_back(entry.path().filename().string());
  std::sort(runs.begin(), runs.end());
  REQUIRE(runs.size() == 2);
  CHECK(runs[0].rfind("07_", 0) == 0);
  const std::string latest = root + "/latest";
  REQUIRE(std::filesystem::is_symlink(latest));
  CHECK(std::filesystem::read_symlink(latest).string() == runs[1]);  // relative
  CHECK(read_all(dir / "log2.txt").find("results        " + root + "/" + runs[1]) !=
        std::string::npos);

  // The poses: KITTI equal to --out, TUM the same poses at the scans' timestamps (1..4).
  const std::string first_run = root + "/" + runs[0];
  CHECK(read_all(first_run + "/poses_kitti.txt") == read_all(dir / "est.txt"));
  const Trajectory tum = read_trajectory(first_run + "/poses_tum.txt");
  const PoseList kitti = read_trajectory(first_run + "/poses_kitti.txt").poses;
  const std::vector<double> times = read_times(dir / "07/times.txt");
  REQUIRE(tum.poses.size() == 4);
  REQUIRE(kitti.size() == 4);
  for (std::size_t i = 0; i < 4; ++i) {
    CHECK(tum.timestamps[i] == Approx(times[i + 1]).margin(1e-6));
    CHECK(dslo::test::max_abs_diff(tum.poses[i], kitti[i]) < 1e-8);
  }

  const auto settings = nlohmann::json::parse(read_all(first_run + "/settings.json"));
  CHECK(settings["sequence"]["first_frame"] == 1);
  CHECK(settings["sequence"]["last_frame"] == 4);
  CHECK(settings["sequence"]["layout"] == "kitti");
  CHECK(settings["calibration"]["source"] == dir / "07/calib.txt");
  CHECK(settings["options"]["refine"]["enabled"] == true);
  CHECK(settings["options"]["threads"] == 1);
  CHECK(settings["model"]["path"] == weights);
  const auto latency = nlohmann::json::parse(read_all(first_run + "/latency.json"));
  CHECK(latency["push"]["frames"] == 3);  // the frames after the first
  CHECK(latency["push"]["p50_ms"].get<double>() > 0);
  CHECK(latency.contains("refine"));
  const auto metrics = nlohmann::json::parse(read_all(first_run + "/metrics.json"));
  CHECK(metrics["frames"] == 4);
  CHECK(metrics["ground_truth"] == dir / "07/poses.txt");
  CHECK(metrics["ate_rmse_m"].get<double>() >= 0);
  CHECK(metrics["rte_pct"].is_null());  // 4 frames: no 100 m segment
  const std::string frames = read_all(first_run + "/frames.csv");
  CHECK(frames.rfind("frame,timestamp_s,status,", 0) == 0);
  CHECK(std::count(frames.begin(), frames.end(), '\n') == 5);
  CHECK(frames.find("\n1,0.100000,first_frame,") != std::string::npos);
  {  // every row has the header's columns
    std::istringstream rows(frames);
    std::string header, row;
    std::getline(rows, header);
    const auto columns = std::count(header.begin(), header.end(), ',');
    CHECK(header.find(",refine_inliers,") != std::string::npos);
    while (std::getline(rows, row)) CHECK(std::count(row.begin(), row.end(), ',') == columns);
  }
  CHECK(read_all(first_run + "/summary.txt").find("frames         4 (3 ok, 1 first") !=
        std::string::npos);
}
