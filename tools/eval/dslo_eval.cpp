// dslo_eval EST GT [--plot FILE.svg] [--json]
// The KITTI odometry metric (RTE %, RRE deg/100 m, per segment length) plus ATE and RPE.
#include <cstdio>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/cli.hpp"
#include "common/metrics.hpp"
#include "common/pose_io.hpp"
#include "common/svg_plot.hpp"
#include "dslo/error.hpp"

namespace {

constexpr const char* kHelp = R"(usage: dslo_eval EST GT [--plot FILE.svg] [--json]

Evaluates an estimated trajectory against ground truth, both in KITTI format (one 3x4
row-major pose a line) or TUM format (timestamp tx ty tz qx qy qz qw), one pose per frame,
same frame count.

Metrics:
  RTE, RRE   the KITTI odometry devkit metric: segments of 100..800 m starting every 10th
             frame; translational error in %, rotational error in deg/100 m; mean over all
             segments, and a table per segment length
  ATE        RMSE of positions after a rigid (no scale) Umeyama alignment [m]
  RPE        frame-to-frame relative pose error, RMSE of translation [m] and rotation [deg]

options:
  --plot FILE.svg   write a top-down plot (x-z plane of camera 0) of estimate and ground truth
  --json            print the results as JSON instead of text
  -h, --help        this help

exit codes: 0 ok, 1 bad input file, 2 usage error
)";

nlohmann::json to_json(const dslo::tools::KittiMetrics& k, const dslo::tools::AteRpe& a,
                       std::size_t frames) {
  nlohmann::json j;
  j["frames"] = frames;
  j["trajectory_length_m"] = k.trajectory_length_m;
  j["segments"] = k.segments.size();
  j["rte_pct"] = k.t_err_pct;
  j["rre_deg_per_100m"] = k.r_err_deg_per_100m;
  j["ate_rmse_m"] = a.ate_rmse_m;
  j["rpe_trans_rmse_m"] = a.rpe_trans_rmse_m;
  j["rpe_rot_rmse_deg"] = a.rpe_rot_rmse_deg;
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& r : k.per_length) {
    rows.push_back({{"length_m", r.length_m},
                    {"segments", r.segments},
                    {"rte_pct", r.t_err_pct},
                    {"rre_deg_per_100m", r.r_err_deg_per_100m}});
  }
  j["per_length"] = rows;
  return j;
}

void print_text(const dslo::tools::KittiMetrics& k, const dslo::tools::AteRpe& a,
                std::size_t frames) {
  std::printf("frames               %zu\n", frames);
  std::printf("trajectory length    %.1f m\n", k.trajectory_length_m);
  std::printf("segments             %zu\n", k.segments.size());
  std::printf("RTE                  %.4f %%\n", k.t_err_pct);
  std::printf("RRE                  %.4f deg/100 m\n", k.r_err_deg_per_100m);
  std::printf("ATE (rigid, RMSE)    %.4f m\n", a.ate_rmse_m);
  std::printf("RPE translation      %.4f m (RMSE, frame to frame)\n", a.rpe_trans_rmse_m);
  std::printf("RPE rotation         %.4f deg (RMSE, frame to frame)\n", a.rpe_rot_rmse_deg);
  std::printf("\n  length [m]  segments     RTE [%%]  RRE [deg/100 m]\n");
  for (const auto& r : k.per_length) {
    if (r.segments == 0) {
      std::printf("  %10.0f  %8zu  %10s  %15s\n", r.length_m, r.segments, "-", "-");
    } else {
      std::printf("  %10.0f  %8zu  %10.4f  %15.4f\n", r.length_m, r.segments, r.t_err_pct,
                  r.r_err_deg_per_100m);
    }
  }
}

int eval_main(int argc, char** argv) {
  using namespace dslo::tools;
  ArgParser parser("dslo_eval", kHelp);
  std::string plot_path;
  bool json = false;
  parser.option("--plot", &plot_path);
  parser.flag("--json", &json);
  std::vector<std::string> args;
  if (!parser.parse(argc, argv, args, 2, 2)) return 0;
  const std::string& est_path = args[0];
  const std::string& gt_path = args[1];

  const Trajectory est = read_trajectory(est_path);
  const Trajectory gt = read_trajectory(gt_path);
  if (est.poses.size() != gt.poses.size()) {
    throw dslo::Error("different lengths: " + est_path + " has " +
                      std::to_string(est.poses.size()) + " poses, " + gt_path + " has " +
                      std::to_string(gt.poses.size()));
  }
  const KittiMetrics kitti = kitti_metrics(est.poses, gt.poses);
  if (!kitti.has_segments()) {
    char length[32];
    std::snprintf(length, sizeof length, "%.1f", kitti.trajectory_length_m);
    throw dslo::Error(gt_path + ": trajectory too short for any segment (" + length +
                      " m travelled; the shortest KITTI segment is 100 m)");
  }
  const AteRpe ate = ate_rpe(est.poses, gt.poses);
  if (!plot_path.empty()) {
    write_trajectory_svg(
        plot_path, {{"ground truth", "#222222", &gt.poses}, {"estimate", "#d62728", &est.poses}},
        est_path + " vs " + gt_path);
  }
  if (json) {
    std::printf("%s\n", to_json(kitti, ate, gt.poses.size()).dump(2).c_str());
  } else {
    print_text(kitti, ate, gt.poses.size());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return dslo::tools::run_tool("dslo_eval", [&] { return eval_main(argc, argv); });
}
