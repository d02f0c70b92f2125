// dslo_run SEQUENCE_DIR: runs dslo::Odometry over a KITTI-format sequence and writes one pose
// per frame, with a progress display and a latency / accuracy summary.
#include <chrono>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/cli.hpp"
#include "common/kitti_io.hpp"
#include "common/metrics.hpp"
#include "common/model_path.hpp"
#include "common/pose_io.hpp"
#include "common/progress.hpp"
#include "common/stats.hpp"
#include "dslo/error.hpp"
#include "dslo/model.hpp"
#include "dslo/odometry.hpp"

namespace {

constexpr const char* kHelp = R"(usage: dslo_run SEQUENCE_DIR [options]

Runs DSLO LiDAR odometry over a KITTI-format sequence folder
  SEQUENCE_DIR/velodyne/NNNNNN.bin   scans (float32 x, y, z, intensity), read in name order
  SEQUENCE_DIR/calib.txt             the Tr: line (Velodyne -> camera 0)
  SEQUENCE_DIR/times.txt             timestamps [s] (optional; else 0.1 s a frame)
and writes one pose a frame: T_world_cur of camera 0, the KITTI ground-truth convention
(the first frame is the identity), flushed line by line.

options:
  --weights FILE     model file (default: models/dslo_default.safetensors of the source tree
                     this binary was configured from, else dslo_default.safetensors next to
                     the binary or in ../share/dslo/)
  --out FILE         write poses to FILE (default: standard output; messages then go to
                     standard error)
  --format F         kitti (3x4 row-major, default) or tum (timestamp tx ty tz qx qy qz qw)
  --threads N        OpenMP threads inside the engine (default 0: OpenMP's default)
  --first I          first frame index to run (default 0)
  --last J           last frame index to run, inclusive (default: the last scan)
  --gt FILE          ground truth for the summary's RTE/RRE (default: SEQUENCE_DIR/poses.txt,
                     or poses/NAME.txt beside the sequences folder, KITTI layout, if present)
  --quiet            no progress display
  --no-reuse         switch off pyramid reuse (same poses, slower)
  --no-sequential-init  coarse estimate every pair instead of starting from the previous pose
  --no-temporal      no motion-information relay: zero LSTM state every pair
  --relay M          learned (default) or nearest (copy the nearest point's state)
  --refine           scan-to-map refinement after the network (the default, docs/refinement.md):
                     the poses written are the refined ones
  --no-refine        the network alone (the paper's method, the library's default)
  --refine-prior P   network (default) or cv: constant velocity, the network not run at all
  --refine-seed      the network's next pair starts from the refined pose
  --no-deskew        do not de-skew the scans: they are instantaneous already (simulated, or
                     motion-compensated); de-skewing such scans costs accuracy
  -h, --help         this help

Every frame passes the library's health check (include/dslo/odometry.hpp, "Frame health"): a
frame that fails it (empty, too few points, degenerate, non-finite, implausible motion) is
reported as it happens, written with the library's constant-velocity guess, and counted by
status in the summary. A run in which no frame after the first got an estimate fails (exit 1).
exit codes: 0 ok, 1 runtime error (missing folder, no scans, bad .bin, bad calib, model), 2 usage
)";

struct RunArgs {
  std::string sequence_dir, weights, out, format = "kitti", threads = "0", first = "0", last, gt;
  std::string relay = "learned", refine_prior = "network";
  bool quiet = false, no_reuse = false, no_sequential_init = false, no_temporal = false;
  bool refine = false, no_refine = false, refine_seed = false, no_deskew = false;
};

/// Picks the model file: --weights, else the default model (see --help).
std::string resolve_weights(const std::string& weights) {
  if (!weights.empty()) return weights;
  return dslo::tools::find_default_model(DSLO_SOURCE_MODELS_DIR);
}

struct RunReport {
  dslo::tools::PoseList poses;     ///< T_world_cur, one a frame run
  std::vector<double> timestamps;  ///< [s]
  std::vector<double> latency_ms;  ///< wall clock of push(), frames after the first
  std::map<dslo::FrameStatus, std::size_t> by_status;   ///< frames of each status
  std::map<dslo::RefineStatus, std::size_t> by_refine;  ///< ... of each refinement status
  std::size_t refine_cv = 0;                            ///< refined from constant velocity
  std::vector<double> refine_ms;                        ///< the refinement's time, after the first
  [[nodiscard]] std::size_t count(dslo::FrameStatus s) const {
    const auto it = by_status.find(s);
    return it == by_status.end() ? 0 : it->second;
  }
};

RunReport run_frames(const dslo::tools::KittiSequence& seq, dslo::Odometry& odometry,
                     std::size_t first, std::size_t last, dslo::tools::PoseFormat format,
                     std::FILE* poses_out, std::FILE* log, bool quiet) {
  using Clock = std::chrono::steady_clock;
  RunReport report;
  const std::size_t total = last - first + 1;
  dslo::tools::Progress progress(log, total, quiet);
  std::vector<float> scan;  // reused: 4 floats a point
  Eigen::Isometry3d T_world_cur = Eigen::Isometry3d::Identity();
  const auto start = Clock::now();
  for (std::size_t i = first; i <= last; ++i) {
    dslo::tools::read_velodyne_bin(seq.scan_paths[i], scan);
    const double timestamp =
        i < seq.timestamps.size() ? seq.timestamps[i] : 0.1 * static_cast<double>(i);
    const auto t0 = Clock::now();
    const dslo::FrameResult result = odometry.push(scan.data(), scan.size() / 4, 4, timestamp);
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    ++report.by_status[result.status];
    if (result.refine.status != dslo::RefineStatus::kOff) {
      ++report.by_refine[result.refine.status];
      if (result.refine.constant_velocity) ++report.refine_cv;
      if (i > first) report.refine_ms.push_back(result.timings.refine);
      if (dslo::is_fallback(result.refine.status) && !quiet)
        std::fprintf(log, "%sframe %zu: refinement fell back (%s, %d of %d points matched)\n",
                     progress.mode() == dslo::tools::Progress::Mode::kBar ? "\n" : "", i,
                     dslo::to_string(result.refine.status), result.refine.matched,
                     result.refine.source_points);
    }
    if (result.status != dslo::FrameStatus::kInvalidInput) {
      T_world_cur = result.T_world_cur;  // the estimate, or the library's guess
    }
    if (!result.ok() && result.status != dslo::FrameStatus::kFirstFrame &&
        result.status != dslo::FrameStatus::kRefineFallback && !quiet) {
      std::fprintf(log, "%sframe %zu (%s): %s (%zu of %zu points kept), constant-velocity guess\n",
                   progress.mode() == dslo::tools::Progress::Mode::kBar ? "\n" : "", i,
                   seq.scan_paths[i].c_str(), dslo::to_string(result.status), result.points_kept,
                   result.points_in);
    }
    if (i > first) report.latency_ms.push_back(ms);  // the first push only caches a pyramid
    report.poses.push_back(T_world_cur.matrix());
    report.timestamps.push_back(timestamp);
    dslo::tools::write_pose_line(poses_out, format, report.poses.back(), timestamp);
    std::fflush(poses_out);
    progress.update(i - first + 1, std::chrono::duration<double>(Clock::now() - start).count(), ms);
  }
  progress.finish();
  return report;
}

/// RTE/RRE (and ATE/RPE) against ground truth, or a line saying why not.
void print_accuracy(std::FILE* log, const std::string& gt_path, bool gt_explicit,
                    const RunReport& report, std::size_t first, std::size_t last) {
  using namespace dslo::tools;
  if (gt_path.empty()) {
    std::fprintf(log, "accuracy       no ground truth (pass --gt FILE)\n");
    return;
  }
  const PoseList gt = read_trajectory(gt_path).poses;
  if (gt.size() <= last) {
    const std::string why = gt_path + ": " + std::to_string(gt.size()) +
                            " poses, too few for frames " + std::to_string(first) + ".." +
                            std::to_string(last);
    if (gt_explicit) throw dslo::Error(why);
    std::fprintf(log, "accuracy       not evaluated (%s)\n", why.c_str());
    return;
  }
  const PoseList gt_run = rebase(gt, first, last);
  std::fprintf(log, "ground truth   %s\n", gt_path.c_str());
  const KittiMetrics k = kitti_metrics(report.poses, gt_run);
  if (k.has_segments()) {
    std::fprintf(log, "RTE            %.3f %%  (KITTI devkit, %zu segments)\n", k.t_err_pct,
                 k.segments.size());
    std::fprintf(log, "RRE            %.3f deg/100 m\n", k.r_err_deg_per_100m);
  } else {
    std::fprintf(
        log, "RTE/RRE        n/a: %.1f m travelled, shorter than the shortest segment (100 m)\n",
        k.trajectory_length_m);
  }
  if (report.poses.size() >= 2) {
    const AteRpe a = ate_rpe(report.poses, gt_run);
    std::fprintf(log, "ATE            %.3f m (rigid alignment, RMSE)\n", a.ate_rmse_m);
    std::fprintf(log, "RPE            %.4f m, %.4f deg (frame to frame, RMSE)\n",
                 a.rpe_trans_rmse_m, a.rpe_rot_rmse_deg);
  }
}

int run_main(int argc, char** argv) {
  using namespace dslo::tools;
  RunArgs a;
  ArgParser parser("dslo_run", kHelp);
  parser.option("--weights", &a.weights);
  parser.option("--out", &a.out);
  parser.option("--format", &a.format);
  parser.option("--threads", &a.threads);
  parser.option("--first", &a.first);
  parser.option("--last", &a.last);
  parser.option("--gt", &a.gt);
  parser.flag("--quiet", &a.quiet);
  parser.flag("--no-reuse", &a.no_reuse);
  parser.flag("--no-sequential-init", &a.no_sequential_init);
  parser.flag("--no-temporal", &a.no_temporal);
  parser.option("--relay", &a.relay);
  parser.flag("--refine", &a.refine);
  parser.flag("--no-refine", &a.no_refine);
  parser.option("--refine-prior", &a.refine_prior);
  parser.flag("--refine-seed", &a.refine_seed);
  parser.flag("--no-deskew", &a.no_deskew);
  std::vector<std::string> args;
  if (!parser.parse(argc, argv, args, 1, 1)) return 0;
  a.sequence_dir = args[0];
  PoseFormat format;
  try {
    format = parse_pose_format(a.format);
  } catch (const dslo::Error& e) {
    throw UsageError("--format: " + e.problem());
  }
  dslo::OdometryOptions options;
  options.num_threads = static_cast<int>(parse_long("--threads", a.threads, 0, 1024));
  options.reuse_pyramid = !a.no_reuse;
  options.sequential_init = !a.no_sequential_init;
  options.temporal = !a.no_temporal;
  if (a.relay == "learned") {
    options.relay = dslo::RelayMode::kLearned;
  } else if (a.relay == "nearest") {
    options.relay = dslo::RelayMode::kNearest;
  } else {
    throw UsageError("--relay: expected learned or nearest, got '" + a.relay + "'");
  }
  // On by default: on every simulated sequence measured (docs/refinement.md) the refined poses
  // are far better than the network's alone.
  if (a.refine && a.no_refine) throw UsageError("--refine and --no-refine exclude each other");
  options.refine.enabled = !a.no_refine;
  options.refine.deskew = !a.no_deskew;
  options.refine.seed_network = a.refine_seed;
  if (a.refine_prior == "network") {
    options.refine.prior = dslo::RefinePrior::kNetwork;
  } else if (a.refine_prior == "cv") {
    options.refine.prior = dslo::RefinePrior::kConstantVelocity;
  } else {
    throw UsageError("--refine-prior: expected network or cv, got '" + a.refine_prior + "'");
  }
  if (a.no_refine && (a.refine_prior != "network" || a.refine_seed || a.no_deskew))
    throw UsageError("--refine-prior, --refine-seed and --no-deskew need the refinement");
  const long first_arg = parse_long("--first", a.first, 0, 1L << 40);
  const long last_arg = a.last.empty() ? -1 : parse_long("--last", a.last, 0, 1L << 40);
  if (last_arg >= 0 && last_arg < first_arg) throw UsageError("--last is before --first");

  const KittiSequence seq = open_kitti_sequence(a.sequence_dir);
  // An explicit ground truth is read now, so a wrong path fails before the first frame runs.
  if (!a.gt.empty()) (void)read_trajectory(a.gt);
  const auto first = static_cast<std::size_t>(first_arg);
  const std::size_t last =
      last_arg < 0 ? seq.scan_paths.size() - 1 : static_cast<std::size_t>(last_arg);
  if (last >= seq.scan_paths.size()) {
    throw dslo::Error(a.sequence_dir + ": frame " + std::to_string(last) +
                      " asked, the sequence has " + std::to_string(seq.scan_paths.size()) +
                      " scans (0.." + std::to_string(seq.scan_paths.size() - 1) + ")");
  }

  std::unique_ptr<std::FILE, int (*)(std::FILE*)> out_file(nullptr, &std::fclose);
  std::FILE* poses_out = stdout;
  if (!a.out.empty()) {
    out_file.reset(std::fopen(a.out.c_str(), "w"));
    if (!out_file) throw dslo::Error(a.out + ": cannot open for writing");
    poses_out = out_file.get();
  }
  std::FILE* log = poses_out == stdout ? stderr : stdout;  // keep poses and messages apart

  const std::string weights = resolve_weights(a.weights);
  const auto model = dslo::Model::load(weights);
  std::fprintf(log, "model          %s\n", model->path().c_str());
  std::fprintf(log, "description    %s\n",
               model->description().empty() ? "(none in the file)" : model->description().c_str());
  std::fprintf(log, "sequence       %s: frames %zu..%zu of %zu\n", a.sequence_dir.c_str(), first,
               last, seq.scan_paths.size());
  std::fflush(log);

  std::unique_ptr<dslo::Odometry> odometry;
  try {
    odometry = std::make_unique<dslo::Odometry>(model, seq.T_cam_lidar, options);
  } catch (const dslo::Error& e) {  // the calibration is the only input here that can be wrong
    throw dslo::Error(seq.calib_path + ": Tr refused: " + e.problem());
  }
  const RunReport report = run_frames(seq, *odometry, first, last, format, poses_out, log, a.quiet);
  if (out_file && std::fflush(out_file.get()) != 0) throw dslo::Error(a.out + ": write error");

  const LatencyStats lat = latency_stats(report.latency_ms);
  const std::size_t ok = report.count(dslo::FrameStatus::kOk);
  const std::size_t firsts = report.count(dslo::FrameStatus::kFirstFrame);
  const std::size_t failed = report.poses.size() - ok - firsts;
  std::string breakdown;
  for (const auto& [status, n] : report.by_status)
    if (status != dslo::FrameStatus::kOk && status != dslo::FrameStatus::kFirstFrame)
      breakdown +=
          (breakdown.empty() ? ": " : ", ") + std::to_string(n) + " " + dslo::to_string(status);
  std::fprintf(log, "frames         %zu (%zu ok, %zu first, %zu failed the health check%s)\n",
               report.poses.size(), ok, firsts, failed, breakdown.c_str());
  if (failed > 0)
    std::fprintf(log, "               the failed frames' poses are the constant-velocity guess\n");
  std::fprintf(log, "latency        median %.1f ms, p95 %.1f ms (%zu frames after the first)\n",
               lat.p50, lat.p95, lat.count);
  if (options.refine.enabled) {
    std::string counts;
    for (const auto& [status, n] : report.by_refine)
      counts += (counts.empty() ? "" : ", ") + std::to_string(n) + " " + dslo::to_string(status);
    const LatencyStats rl = latency_stats(report.refine_ms);
    std::fprintf(log, "refinement     %s; %zu from constant velocity\n", counts.c_str(),
                 report.refine_cv);
    std::fprintf(log, "               median %.1f ms, p95 %.1f ms of the latency\n", rl.p50,
                 rl.p95);
  }
  if (!a.out.empty()) std::fprintf(log, "poses          %s\n", a.out.c_str());
  const std::string gt_path = a.gt.empty() ? find_ground_truth(a.sequence_dir) : a.gt;
  print_accuracy(log, gt_path, !a.gt.empty(), report, first, last);
  if (ok == 0 && report.poses.size() > firsts)
    throw dslo::Error(a.sequence_dir + ": no frame of " + std::to_string(report.poses.size()) +
                      " got an estimate (every one failed the health check" + breakdown +
                      "): check the scans and calib.txt");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return dslo::tools::run_tool("dslo_run", [&] { return run_main(argc, argv); });
}
