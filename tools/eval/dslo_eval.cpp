// dslo_eval EST GT [--plot FILE.svg] [--json]
// The KITTI odometry metric (RTE %, RRE deg/100 m, per segment length) plus ATE and RPE.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/cli.hpp"
#include "common/metrics.hpp"
#include "common/metrics_json.hpp"
#include "common/pose_io.hpp"
#include "common/svg_plot.hpp"
#include "dslo/error.hpp"

namespace {

constexpr const char* kHelp =
    R"(usage: dslo_eval EST GT [--plot FILE.svg] [--json] [--max-dt S] [--by-index]

Evaluates an estimated trajectory against ground truth, each in KITTI format (one 3x4
row-major pose a line) or TUM format (timestamp tx ty tz qx qy qz qw).
  both TUM    each estimate pose is paired with the ground-truth pose nearest in time (within
              --max-dt), so a run over part of a sequence (dslo_run --first/--last) is
              evaluated against the full ground truth
  otherwise   pose i with pose i: the same pose count

Metrics:
  RTE, RRE   the KITTI odometry devkit metric: segments of 100..800 m starting every 10th
             frame; translational error in %, rotational error in deg/100 m; mean over all
             segments, and a table per segment length
  ATE        RMSE of positions after a rigid (no scale) Umeyama alignment [m]
  RPE        frame-to-frame relative pose error, RMSE of translation [m] and rotation [deg]

options:
  --plot FILE.svg   write a top-down plot (x-z plane of camera 0) of estimate and ground truth
  --json            print the results as JSON instead of text
  --max-dt S        the largest timestamp difference of a pair, both TUM [s] (default 0.01)
  --by-index        pair pose i with pose i even when both files have timestamps
  -h, --help        this help

exit codes: 0 ok, 1 bad input file, 2 usage error
)";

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
  std::string plot_path, max_dt_text = "0.01";
  bool json = false, by_index = false;
  parser.option("--plot", &plot_path);
  parser.flag("--json", &json);
  parser.option("--max-dt", &max_dt_text);
  parser.flag("--by-index", &by_index);
  std::vector<std::string> args;
  if (!parser.parse(argc, argv, args, 2, 2)) return 0;
  const std::string& est_path = args[0];
  const std::string& gt_path = args[1];

  const double max_dt = parse_double("--max-dt", max_dt_text, 0.0, 1e9);

  const Trajectory est = read_trajectory(est_path);
  Trajectory gt = read_trajectory(gt_path);
  // Both in TUM format: pair by time, so an estimate of part of the sequence (or at another
  // rate than the ground truth) meets the ground-truth poses taken at its own instants.
  nlohmann::json alignment = {{"by", "index"}};
  std::string alignment_text;
  PoseList est_poses = est.poses;
  if (est.poses.empty()) throw dslo::Error(est_path + ": no poses");
  if (!est.timestamps.empty() && !gt.timestamps.empty() && !by_index) {
    std::vector<std::size_t> matched;
    try {
      matched = associate_by_timestamp(est.timestamps, gt.timestamps, max_dt);
    } catch (const dslo::Error& e) {
      throw dslo::Error(est_path + " against " + gt_path + ": " + e.problem() +
                        " (--max-dt sets the tolerance, --by-index pairs pose i with pose i)");
    }
    double worst_dt = 0;
    PoseList paired;
    for (std::size_t i = 0; i < matched.size(); ++i) {
      paired.push_back(gt.poses[matched[i]]);
      worst_dt = std::max(worst_dt, std::abs(gt.timestamps[matched[i]] - est.timestamps[i]));
    }
    alignment = {{"by", "timestamp"},
                 {"ground_truth_poses", gt.poses.size()},
                 {"first_matched", matched.front()},
                 {"last_matched", matched.back()},
                 {"max_dt_s", worst_dt}};
    char line[160];
    std::snprintf(line, sizeof line,
                  "by timestamp: %zu poses to ground-truth poses %zu..%zu of %zu"
                  " (largest |dt| %.6f s)",
                  matched.size(), matched.front(), matched.back(), gt.poses.size(), worst_dt);
    alignment_text = line;
    // Both re-expressed in the frame of their first pair, so that the plot starts them together
    // (the metrics do not change: each is invariant to a rigid change of the world frame).
    gt.poses = rebase(paired, 0, paired.size() - 1);
    est_poses = rebase(est_poses, 0, est_poses.size() - 1);
  } else if (est_poses.size() != gt.poses.size()) {
    throw dslo::Error("different lengths: " + est_path + " has " +
                      std::to_string(est_poses.size()) + " poses, " + gt_path + " has " +
                      std::to_string(gt.poses.size()) +
                      (by_index ? "" : " (two TUM files would be paired by timestamp)"));
  }
  const KittiMetrics kitti = kitti_metrics(est_poses, gt.poses);
  if (!kitti.has_segments()) {
    char length[32];
    std::snprintf(length, sizeof length, "%.1f", kitti.trajectory_length_m);
    throw dslo::Error(gt_path + ": trajectory too short for any segment (" + length +
                      " m travelled; the shortest KITTI segment is 100 m)");
  }
  const AteRpe ate = ate_rpe(est_poses, gt.poses);
  if (!plot_path.empty()) {
    write_trajectory_svg(
        plot_path, {{"ground truth", "#222222", &gt.poses}, {"estimate", "#d62728", &est_poses}},
        est_path + " vs " + gt_path);
  }
  if (json) {
    nlohmann::json j = metrics_json(kitti, ate, gt.poses.size());
    j["alignment"] = alignment;
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    if (!alignment_text.empty()) std::printf("aligned              %s\n", alignment_text.c_str());
    print_text(kitti, ate, gt.poses.size());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return dslo::tools::run_tool("dslo_eval", [&] { return eval_main(argc, argv); });
}
