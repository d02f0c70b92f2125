// dslo_run SEQUENCE_DIR: runs dslo::Odometry over a folder of scans (KITTI layout or plain;
// .bin, .pcd, .ply) and writes one pose per frame, with a progress display and a latency /
// accuracy summary, optionally into a results folder per run (run/results.hpp).
#include <chrono>
#include <cstdarg>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/cli.hpp"
#include "common/kitti_io.hpp"
#include "common/metrics.hpp"
#include "common/metrics_json.hpp"
#include "common/model_path.hpp"
#include "common/pose_io.hpp"
#include "common/progress.hpp"
#include "common/scan_io.hpp"
#include "common/scan_sequence.hpp"
#include "common/stats.hpp"
#include "dslo/error.hpp"
#include "dslo/model.hpp"
#include "dslo/odometry.hpp"
#include "dslo/version.hpp"
#include "run/results.hpp"

namespace {

constexpr const char* kHelp = R"(usage: dslo_run SEQUENCE_DIR [options]

Runs DSLO LiDAR odometry over a folder of scans, in either layout:
  KITTI   SEQUENCE_DIR/velodyne/NNNNNN.EXT  numbered 0, 1, 2, ... without a gap
  plain   SEQUENCE_DIR/*.EXT                 the scan files themselves, in name order (digit
                                             runs by value: 2.pcd before 10.pcd)
EXT is .bin (KITTI: float32 x, y, z, intensity), .pcd or .ply (read through PCL, in builds
where PCL was found), one format a sequence. Beside the scans, both optional:
  SEQUENCE_DIR/calib.txt   the Tr: line, sensor -> camera 0 (else --sensor-to-body, else identity)
  SEQUENCE_DIR/times.txt   timestamps [s], one a scan in scan order (else 0.1 s a frame)
and writes one pose a frame: T_world_cur of camera 0, the KITTI ground-truth convention
(the first frame is the identity), flushed line by line.

options:
  --weights FILE     model file (default: models/dslo_default.safetensors of the source tree
                     this binary was configured from, else dslo_default.safetensors next to
                     the binary or in ../share/dslo/)
  --out FILE         write poses to FILE (default: standard output, unless --results; messages
                     then go to standard error)
  --format F         the format of --out: kitti (3x4 row-major, default) or tum (timestamp tx
                     ty tz qx qy qz qw)
  --results DIR      a results folder for this run, DIR/NAME_YYYYMMDD_HHMMSS/ (NAME: the
                     sequence folder's name), DIR/latest pointing at it: poses_kitti.txt,
                     poses_tum.txt, frames.csv, settings.json, latency.json, metrics.json (with
                     ground truth), summary.txt
  --sensor-to-body T the sensor -> camera-0 transform, instead of calib.txt: 12 numbers (3x4
                     row-major like KITTI's Tr), 7 numbers (tx ty tz qx qy qz qw), 'identity', or
                     'flu' (the rotation alone of a sensor with x forward, y left, z up: ROS
                     REP 103, Velodyne; right for one mounted about as high as KITTI's, 1.73 m)
  --calib FILE       a KITTI calib.txt elsewhere (its Tr: line), instead of SEQUENCE_DIR's
  --threads N        OpenMP threads inside the engine (default 0: OpenMP's default)
  --first I          first frame index to run (default 0)
  --last J           last frame index to run, inclusive (default: the last scan)
  --gt FILE          ground truth for the summary's RTE/RRE (default: SEQUENCE_DIR/poses.txt,
                     or poses/NAME.txt beside the sequences folder, KITTI layout, if present)
  --quiet            no progress display
  --no-reuse         switch off pyramid reuse (same poses, slower)
  --no-sequential-init  coarse estimate every pair instead of starting from the previous pose
  --no-scale-init    start from the previous pose unscaled when a pair's interval differs
                     from the previous pair's by more than 25 % (dropped frames; the paper's)
  --temporal         the paper's motion-information relay: the previous pair's LSTM state
                     carried to the next (off by default: with the shipped model it measured
                     worse, models/MODEL_CARD.md)
  --no-temporal      no relay, zero LSTM state every pair (the default)
  --relay M          learned (default) or nearest (copy the nearest point's state)
  --mirror-average   also run the network on every scan mirrored left-right and average the
                     two poses (a left-right bias of the weights cancels; twice the network's
                     time: docs/network.md, "Mirror averaging")
  --refine           scan-to-map refinement after the network (the default, docs/refinement.md):
                     the poses written are the refined ones
  --no-refine        the network alone (the paper's method, the library's default)
  --refine-prior P   network (default) or cv: constant velocity, the network not run at all
  --refine-seed      the network's next pair starts from the refined pose
  --no-deskew        do not de-skew the scans: they are instantaneous already (simulated, or
                     motion-compensated); de-skewing such scans costs accuracy
  --deskew           always de-skew (a spinning sensor's raw scans). Default: decided from the
                     first 20 moving frames, registered both ways (the summary says which)
  -h, --help         this help

The model works in camera 0's axes (x right, y down, z forward), the origin about 1.65 m above
the road: scans of a sensor with other axes need their rotation (calib.txt, --sensor-to-body;
a sensor h m up: "0 -1 0 0  0 0 -1 1.65-h  1 0 0 0"). Without either the transform is the
identity, and the run says so.

Every frame passes the library's health check (include/dslo/odometry.hpp, "Frame health"): a
frame that fails it (empty, too few points, degenerate, non-finite, implausible motion) is
reported as it happens, written with the library's constant-velocity guess, and counted by
status in the summary. A run in which no frame after the first got an estimate fails (exit 1).
exit codes: 0 ok, 1 runtime error (missing folder, no scans, bad scan, bad calib, model), 2 usage
)";

struct RunArgs {
  std::string sequence_dir, weights, out, format = "kitti", threads = "0", first = "0", last, gt;
  std::string relay = "learned", refine_prior = "network", results, sensor_to_body, calib;
  bool quiet = false, no_reuse = false, no_sequential_init = false, no_scale_init = false,
       temporal = false, no_temporal = false, mirror_average = false;
  bool refine = false, no_refine = false, refine_seed = false, no_deskew = false, deskew = false;
};

/// Picks the model file: --weights, else the default model (see --help).
std::string resolve_weights(const std::string& weights) {
  if (!weights.empty()) return weights;
  return dslo::tools::find_default_model(DSLO_SOURCE_MODELS_DIR);
}

/// The sensor -> camera-0 transform of a run and where it came from.
struct Calibration {
  Eigen::Isometry3d T_cam_lidar = Eigen::Isometry3d::Identity();
  std::string source;  ///< a calib file, "--sensor-to-body", or "identity"
  std::string note;    ///< what the summary says about it
};

Calibration resolve_calibration(const RunArgs& a, const dslo::tools::ScanSequence& seq) {
  using dslo::tools::UsageError;
  Calibration c;
  const std::string overrides = seq.calib_path.empty() ? "" : " (overrides " + seq.calib_path + ")";
  if (!a.sensor_to_body.empty() && !a.calib.empty())
    throw UsageError("--sensor-to-body and --calib exclude each other");
  if (!a.sensor_to_body.empty()) {
    try {
      c.T_cam_lidar = dslo::tools::parse_sensor_to_body(a.sensor_to_body);
    } catch (const dslo::Error& e) {
      throw UsageError("--sensor-to-body: " + e.problem());
    }
    c.source = "--sensor-to-body";
    c.note = "--sensor-to-body " + a.sensor_to_body + overrides;
  } else if (!a.calib.empty()) {
    c.T_cam_lidar = dslo::tools::read_calib_tr(a.calib);
    c.source = a.calib;
    c.note = a.calib + " (Tr)" + overrides;
  } else if (!seq.calib_path.empty()) {
    c.T_cam_lidar = seq.T_cam_lidar;
    c.source = seq.calib_path;
    c.note = seq.calib_path + " (Tr)";
  } else {
    c.source = "identity";
    c.note =
        "identity: no calib.txt and no --sensor-to-body; the scans go to the model as they "
        "are,\n               and it works in camera-0 axes (x right, y down, z forward): for a "
        "sensor with\n               x forward, y left, z up pass --sensor-to-body flu (or its "
        "calibration)";
  }
  return c;
}

/// The run's messages: to the log stream, and kept for the results folder's summary.txt.
class Log {
 public:
  explicit Log(std::FILE* out) : out_(out) {}
  [[nodiscard]] std::FILE* stream() const noexcept { return out_; }
  [[nodiscard]] const std::string& text() const noexcept { return text_; }
  __attribute__((format(printf, 2, 3))) void say(const char* format, ...) {
    char line[2048];
    va_list args;
    va_start(args, format);
    std::vsnprintf(line, sizeof line, format, args);
    va_end(args);
    std::fputs(line, out_);
    text_ += line;
  }

 private:
  std::FILE* out_;
  std::string text_;
};

/// Where the poses of each frame go: --out (or standard output) in its format, and the results
/// folder's files.
struct PoseSinks {
  std::vector<std::pair<std::FILE*, dslo::tools::PoseFormat>> poses;
  std::FILE* frames_csv = nullptr;  ///< the results folder's per-frame table, or none
};

struct RunReport {
  dslo::tools::PoseList poses;     ///< T_world_cur, one a frame run
  std::vector<double> timestamps;  ///< [s]
  std::vector<double> latency_ms;  ///< wall clock of push(), frames after the first
  std::map<dslo::FrameStatus, std::size_t> by_status;   ///< frames of each status
  std::map<dslo::RefineStatus, std::size_t> by_refine;  ///< ... of each refinement status
  std::size_t refine_cv = 0;                            ///< refined from constant velocity
  bool deskewed = false;                                ///< the last refined frame was de-skewed
  std::size_t deskew_changed = 0;  ///< the frame after which de-skewing stopped (0: it did not)
  std::vector<double> refine_ms;   ///< the refinement's time, after the first
  [[nodiscard]] std::size_t count(dslo::FrameStatus s) const {
    const auto it = by_status.find(s);
    return it == by_status.end() ? 0 : it->second;
  }
};

RunReport run_frames(const dslo::tools::ScanSequence& seq, dslo::Odometry& odometry,
                     std::size_t first, std::size_t last, const PoseSinks& sinks, Log& log,
                     bool quiet) {
  using Clock = std::chrono::steady_clock;
  RunReport report;
  const std::size_t total = last - first + 1;
  dslo::tools::Progress progress(log.stream(), total, quiet);
  const char* after_bar = progress.mode() == dslo::tools::Progress::Mode::kBar ? "\n" : "";
  std::vector<float> scan;  // reused: 4 floats a point
  Eigen::Isometry3d T_world_cur = Eigen::Isometry3d::Identity();
  const auto start = Clock::now();
  for (std::size_t i = first; i <= last; ++i) {
    dslo::tools::read_scan(seq.scan_paths[i], seq.format, scan);
    const double timestamp =
        i < seq.timestamps.size() ? seq.timestamps[i] : 0.1 * static_cast<double>(i);
    const auto t0 = Clock::now();
    const dslo::FrameResult result = odometry.push(scan.data(), scan.size() / 4, 4, timestamp);
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    ++report.by_status[result.status];
    if (result.refine.status != dslo::RefineStatus::kOff) {
      ++report.by_refine[result.refine.status];
      if (result.refine.constant_velocity) ++report.refine_cv;
      if (i > first && report.deskewed && !result.refine.deskewed) report.deskew_changed = i - 1;
      report.deskewed = result.refine.deskewed;
      if (i > first) report.refine_ms.push_back(result.timings.refine);
      if (dslo::is_fallback(result.refine.status) && !quiet)
        log.say("%sframe %zu: refinement fell back (%s, %d of %d points matched)\n", after_bar, i,
                dslo::to_string(result.refine.status), result.refine.matched,
                result.refine.source_points);
    }
    if (result.status != dslo::FrameStatus::kInvalidInput) {
      T_world_cur = result.T_world_cur;  // the estimate, or the library's guess
    }
    if (!result.ok() && result.status != dslo::FrameStatus::kFirstFrame &&
        result.status != dslo::FrameStatus::kRefineFallback && !quiet) {
      log.say("%sframe %zu (%s): %s (%zu of %zu points kept), constant-velocity guess\n", after_bar,
              i, seq.scan_paths[i].c_str(), dslo::to_string(result.status), result.points_kept,
              result.points_in);
    }
    if (i > first) report.latency_ms.push_back(ms);  // the first push only caches a pyramid
    report.poses.push_back(T_world_cur.matrix());
    report.timestamps.push_back(timestamp);
    for (const auto& [out, format] : sinks.poses) {
      dslo::tools::write_pose_line(out, format, report.poses.back(), timestamp);
      std::fflush(out);
    }
    if (sinks.frames_csv != nullptr) {
      const dslo::RefineReport& rr = result.refine;
      std::fprintf(sinks.frames_csv,
                   "%zu,%.6f,%s,%zu,%zu,%.3f,%s,%.3f,%d,%d,%d,%.3f,%.4f,%.6f,%d,%d\n", i, timestamp,
                   dslo::to_string(result.status), result.points_in, result.points_kept, ms,
                   dslo::to_string(rr.status), result.timings.refine, rr.source_points, rr.matched,
                   rr.inliers, rr.threshold, rr.correction, rr.correction_angle,
                   rr.constant_velocity ? 1 : 0, rr.yaw_searched ? 1 : 0);
      std::fflush(sinks.frames_csv);
    }
    progress.update(i - first + 1, std::chrono::duration<double>(Clock::now() - start).count(), ms);
  }
  progress.finish();
  return report;
}

/// RTE/RRE (and ATE/RPE) against ground truth, or a line saying why not. Returns the metrics
/// as JSON (metrics_json) with the ground truth's path, or null when none were computed.
nlohmann::json print_accuracy(Log& log, const std::string& gt_path, bool gt_explicit,
                              const RunReport& report, std::size_t first, std::size_t last) {
  using namespace dslo::tools;
  if (gt_path.empty()) {
    log.say("accuracy       no ground truth (pass --gt FILE)\n");
    return nullptr;
  }
  const PoseList gt = read_trajectory(gt_path).poses;
  if (gt.size() <= last) {
    const std::string why = gt_path + ": " + std::to_string(gt.size()) +
                            " poses, too few for frames " + std::to_string(first) + ".." +
                            std::to_string(last);
    if (gt_explicit) throw dslo::Error(why);
    log.say("accuracy       not evaluated (%s)\n", why.c_str());
    return nullptr;
  }
  const PoseList gt_run = rebase(gt, first, last);
  log.say("ground truth   %s\n", gt_path.c_str());
  const KittiMetrics k = kitti_metrics(report.poses, gt_run);
  if (k.has_segments()) {
    log.say("RTE            %.3f %%  (KITTI devkit, %zu segments)\n", k.t_err_pct,
            k.segments.size());
    log.say("RRE            %.3f deg/100 m\n", k.r_err_deg_per_100m);
  } else {
    log.say("RTE/RRE        n/a: %.1f m travelled, shorter than the shortest segment (100 m)\n",
            k.trajectory_length_m);
  }
  AteRpe a;
  if (report.poses.size() >= 2) {
    a = ate_rpe(report.poses, gt_run);
    log.say("ATE            %.3f m (rigid alignment, RMSE)\n", a.ate_rmse_m);
    log.say("RPE            %.4f m, %.4f deg (frame to frame, RMSE)\n", a.rpe_trans_rmse_m,
            a.rpe_rot_rmse_deg);
  }
  nlohmann::json j = metrics_json(k, a, report.poses.size());
  if (report.poses.size() < 2)  // one frame: no ATE or RPE, rather than zeros that look measured
    for (const char* key : {"ate_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg"}) j[key] = nullptr;
  j["ground_truth"] = gt_path;
  j["first_frame"] = first;
  j["last_frame"] = last;
  return j;
}

nlohmann::json latency_json(const dslo::tools::LatencyStats& s) {
  return {{"frames", s.count}, {"mean_ms", s.mean}, {"p50_ms", s.p50}, {"p90_ms", s.p90},
          {"p95_ms", s.p95},   {"p99_ms", s.p99},   {"max_ms", s.max}};
}

nlohmann::json matrix_json(const Eigen::Isometry3d& T) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({T(r, 0), T(r, 1), T(r, 2), T(r, 3)});
  return rows;
}

int run_main(int argc, char** argv) {
  using namespace dslo::tools;
  RunArgs a;
  ArgParser parser("dslo_run", kHelp);
  parser.option("--weights", &a.weights);
  parser.option("--out", &a.out);
  parser.option("--format", &a.format);
  parser.option("--results", &a.results);
  parser.option("--sensor-to-body", &a.sensor_to_body);
  parser.option("--calib", &a.calib);
  parser.option("--threads", &a.threads);
  parser.option("--first", &a.first);
  parser.option("--last", &a.last);
  parser.option("--gt", &a.gt);
  parser.flag("--quiet", &a.quiet);
  parser.flag("--no-reuse", &a.no_reuse);
  parser.flag("--no-sequential-init", &a.no_sequential_init);
  parser.flag("--no-scale-init", &a.no_scale_init);
  parser.flag("--temporal", &a.temporal);
  parser.flag("--no-temporal", &a.no_temporal);
  parser.option("--relay", &a.relay);
  parser.flag("--mirror-average", &a.mirror_average);
  parser.flag("--refine", &a.refine);
  parser.flag("--no-refine", &a.no_refine);
  parser.option("--refine-prior", &a.refine_prior);
  parser.flag("--refine-seed", &a.refine_seed);
  parser.flag("--no-deskew", &a.no_deskew);
  parser.flag("--deskew", &a.deskew);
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
  options.scale_init = !a.no_scale_init;
  if (a.temporal && a.no_temporal)
    throw UsageError("--temporal and --no-temporal exclude each other");
  options.temporal = a.temporal;
  options.mirror_average = a.mirror_average;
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
  if (a.deskew && a.no_deskew) throw UsageError("--deskew and --no-deskew exclude each other");
  options.refine.deskew = !a.no_deskew;
  options.refine.deskew_auto = !a.deskew;
  options.refine.seed_network = a.refine_seed;
  if (a.refine_prior == "network") {
    options.refine.prior = dslo::RefinePrior::kNetwork;
  } else if (a.refine_prior == "cv") {
    options.refine.prior = dslo::RefinePrior::kConstantVelocity;
  } else {
    throw UsageError("--refine-prior: expected network or cv, got '" + a.refine_prior + "'");
  }
  if (a.no_refine && (a.refine_prior != "network" || a.refine_seed || a.no_deskew || a.deskew))
    throw UsageError("--refine-prior, --refine-seed, --deskew and --no-deskew need the refinement");
  const long first_arg = parse_long("--first", a.first, 0, 1L << 40);
  const long last_arg = a.last.empty() ? -1 : parse_long("--last", a.last, 0, 1L << 40);
  if (last_arg >= 0 && last_arg < first_arg) throw UsageError("--last is before --first");

  const ScanSequence seq = open_scan_sequence(a.sequence_dir);
  require_readable(seq.format, seq.scan_paths.front());  // before the model loads
  const Calibration calibration = resolve_calibration(a, seq);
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

  using FilePtr = std::unique_ptr<std::FILE, int (*)(std::FILE*)>;
  auto open_for_writing = [](const std::string& path) {
    FilePtr file(std::fopen(path.c_str(), "w"), &std::fclose);
    if (!file) throw dslo::Error(path + ": cannot open for writing");
    return file;
  };
  std::vector<std::pair<FilePtr, std::string>> files;  // closed (and checked) at the end
  PoseSinks sinks;
  if (!a.out.empty()) {
    files.emplace_back(open_for_writing(a.out), a.out);
    sinks.poses.emplace_back(files.back().first.get(), format);
  } else if (a.results.empty()) {
    sinks.poses.emplace_back(stdout, format);
  }
  // Poses on standard output keep the messages apart, on standard error.
  Log log(sinks.poses.empty() || sinks.poses.front().first != stdout ? stdout : stderr);
  const std::string weights = resolve_weights(a.weights);
  const auto model = dslo::Model::load(weights);
  const std::string description =
      model->description().empty() ? "(none in the file)" : model->description();
  log.say("model          %s\n", model->path().c_str());
  log.say("description    %s\n", description.c_str());
  log.say("sequence       %s: frames %zu..%zu of %zu (%s layout, %s scans)\n",
          a.sequence_dir.c_str(), first, last, seq.scan_paths.size(),
          seq.kitti_layout ? "KITTI" : "plain", extension(seq.format));
  log.say("calibration    %s\n", calibration.note.c_str());
  if (seq.timestamps.empty()) log.say("timestamps     none (no times.txt): 0.1 s a frame\n");
  std::fflush(log.stream());
  const std::string gt_path = a.gt.empty() ? find_ground_truth(a.sequence_dir) : a.gt;

  std::unique_ptr<ResultsFolder> results;
  if (!a.results.empty()) {
    results = std::make_unique<ResultsFolder>(a.results, sequence_name(a.sequence_dir));
    for (const auto& [name, f] : {std::pair{"poses_kitti.txt", PoseFormat::kKitti},
                                  std::pair{"poses_tum.txt", PoseFormat::kTum}}) {
      files.emplace_back(open_for_writing(results->file(name)), results->file(name));
      sinks.poses.emplace_back(files.back().first.get(), f);
    }
    files.emplace_back(open_for_writing(results->file("frames.csv")), results->file("frames.csv"));
    sinks.frames_csv = files.back().first.get();
    std::fprintf(sinks.frames_csv,
                 "frame,timestamp_s,status,points_in,points_kept,latency_ms,refine_status,"
                 "refine_ms,refine_source_points,refine_matched,refine_inliers,"
                 "refine_threshold_m,refine_correction_m,refine_correction_rad,"
                 "refine_constant_velocity,refine_yaw_searched\n");
    nlohmann::json settings;
    settings["dslo_version"] = DSLO_VERSION_STRING;
    settings["command"] = std::vector<std::string>(argv, argv + argc);
    settings["sequence"] = {
        {"dir", a.sequence_dir},
        {"layout", seq.kitti_layout ? "kitti" : "plain"},
        {"scan_dir", seq.scan_dir},
        {"format", extension(seq.format)},
        {"scans", seq.scan_paths.size()},
        {"first_frame", first},
        {"last_frame", last},
        {"first_scan", seq.scan_paths[first]},
        {"timestamps", seq.timestamps.empty() ? nlohmann::json("none: 0.1 s a frame")
                                              : nlohmann::json(seq.dir + "/times.txt")}};
    settings["calibration"] = {{"source", calibration.source},
                               {"T_cam_lidar", matrix_json(calibration.T_cam_lidar)}};
    settings["model"] = {{"path", model->path()}, {"description", model->description()}};
    settings["ground_truth"] = gt_path.empty() ? nlohmann::json() : nlohmann::json(gt_path);
    settings["options"] = {{"threads", options.num_threads},
                           {"reuse_pyramid", options.reuse_pyramid},
                           {"sequential_init", options.sequential_init},
                           {"scale_init", options.scale_init},
                           {"temporal", options.temporal},
                           {"relay", a.relay},
                           {"mirror_average", options.mirror_average},
                           {"refine",
                            {{"enabled", options.refine.enabled},
                             {"prior", a.refine_prior},
                             {"seed_network", options.refine.seed_network},
                             {"deskew", !options.refine.deskew       ? "off"
                                        : options.refine.deskew_auto ? "auto"
                                                                     : "on"}}},
                           {"health",
                            {{"max_speed", options.max_speed},
                             {"max_turn_rate", options.max_turn_rate},
                             {"frame_interval", options.frame_interval},
                             {"min_points", options.min_points},
                             {"min_extent", options.min_extent},
                             {"max_coordinate", options.max_coordinate},
                             {"max_rejections", options.max_rejections}}}};
    results->write_json("settings.json", settings);
  }

  std::unique_ptr<dslo::Odometry> odometry;
  try {
    odometry = std::make_unique<dslo::Odometry>(model, calibration.T_cam_lidar, options);
  } catch (const dslo::Error& e) {  // the calibration is the only input here that can be wrong
    throw dslo::Error(calibration.source + ": Tr refused: " + e.problem());
  }
  const RunReport report = run_frames(seq, *odometry, first, last, sinks, log, a.quiet);
  for (auto& [file, path] : files) {
    if (std::fflush(file.get()) != 0 || std::ferror(file.get()))
      throw dslo::Error(path + ": write error");
  }

  const LatencyStats lat = latency_stats(report.latency_ms);
  const std::size_t ok = report.count(dslo::FrameStatus::kOk);
  const std::size_t firsts = report.count(dslo::FrameStatus::kFirstFrame);
  const std::size_t failed = report.poses.size() - ok - firsts;
  std::string breakdown;
  for (const auto& [status, n] : report.by_status)
    if (status != dslo::FrameStatus::kOk && status != dslo::FrameStatus::kFirstFrame)
      breakdown +=
          (breakdown.empty() ? ": " : ", ") + std::to_string(n) + " " + dslo::to_string(status);
  log.say("frames         %zu (%zu ok, %zu first, %zu failed the health check%s)\n",
          report.poses.size(), ok, firsts, failed, breakdown.c_str());
  if (failed > 0)
    log.say("               the failed frames' poses are the constant-velocity guess\n");
  log.say("latency        median %.1f ms, p95 %.1f ms (%zu frames after the first)\n", lat.p50,
          lat.p95, lat.count);
  nlohmann::json latency = {{"push", latency_json(lat)}};
  if (options.refine.enabled) {
    std::string counts;
    for (const auto& [status, n] : report.by_refine)
      counts += (counts.empty() ? "" : ", ") + std::to_string(n) + " " + dslo::to_string(status);
    const LatencyStats rl = latency_stats(report.refine_ms);
    log.say("refinement     %s; %zu from constant velocity\n", counts.c_str(), report.refine_cv);
    log.say("               median %.1f ms, p95 %.1f ms of the latency\n", rl.p50, rl.p95);
    if (!options.refine.deskew)
      log.say("de-skew        off (--no-deskew)\n");
    else if (!options.refine.deskew_auto)
      log.say("de-skew        on (--deskew)\n");
    else if (report.deskew_changed > 0)
      log.say(
          "de-skew        off after frame %zu: the scans registered better as they are "
          "(instantaneous already)\n",
          report.deskew_changed);
    else
      log.say("de-skew        on (%s)\n", report.deskewed
                                              ? "the scans registered better de-skewed, "
                                                "or too few moving frames to decide"
                                              : "no frame refined");
    latency["refine"] = latency_json(rl);
  }
  if (!a.out.empty()) log.say("poses          %s\n", a.out.c_str());
  if (results) log.say("results        %s\n", results->path().c_str());
  const nlohmann::json metrics = print_accuracy(log, gt_path, !a.gt.empty(), report, first, last);
  if (results) {
    latency["threads"] = options.num_threads;
    results->write_json("latency.json", latency);
    if (!metrics.is_null()) results->write_json("metrics.json", metrics);
    results->write_text("summary.txt", log.text());
  }
  if (ok == 0 && report.poses.size() > firsts)
    throw dslo::Error(a.sequence_dir + ": no frame of " + std::to_string(report.poses.size()) +
                      " got an estimate (every one failed the health check" + breakdown +
                      "): check the scans and the calibration");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return dslo::tools::run_tool("dslo_run", [&] { return run_main(argc, argv); });
}
