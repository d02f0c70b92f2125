// dslo_bench [SEQUENCE_DIR]: per-frame latency of dslo::Odometry, the paper's ablation
// schedules side by side, at several thread counts, with per-stage breakdown, the analytic
// FLOP rate, peak RSS and the environment.
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <omp.h>
#include <sys/resource.h>
#include <nlohmann/json.hpp>

#include "common/cli.hpp"
#include "common/flops.hpp"
#include "common/kitti_io.hpp"
#include "common/model_path.hpp"
#include "common/stats.hpp"
#include "dslo/error.hpp"
#include "dslo/model.hpp"
#include "dslo/odometry.hpp"
#include "dslo/version.hpp"
#include "synth/synth.hpp"

namespace {

constexpr const char* kHelp = R"(usage: dslo_bench [SEQUENCE_DIR] [options]

Per-frame latency of DSLO odometry. Scans are read into memory first (I/O is not timed).
Each schedule runs on a fresh stream: warm-up frames (the first frame and the first pair
included, so the timed frames are steady state), then the timed frames.
Without SEQUENCE_DIR a synthetic sequence is generated (see dslo_synth).

Schedules (the DSLO paper's ablations, same weights):
  full          pyramid reuse + sequential initialisation (the default engine)
  no-seq        without sequential initialisation (coarse estimate every frame)
  no-reuse-seq  without pyramid reuse and without sequential initialisation
  refine        full, then the scan-to-map refinement (docs/refinement.md; stage "refine")
  cv-refine     the refinement alone, from constant velocity (the network not run)

options:
  --weights FILE     model file (default: as dslo_run)
  --frames N         timed frames per schedule (default 100)
  --warmup W         warm-up frames per schedule, >= 2 (default 5)
  --threads LIST     comma-separated thread counts (default 1,2)
  --schedules LIST   comma-separated subset of full,no-seq,no-reuse-seq,refine,cv-refine
                     (default all)
  --columns C        azimuth columns of the synthetic sensor (default 1800)
  --no-deskew        the refine schedules do not de-skew (scans already de-skewed: simulated)
  --json             print the results as JSON
  -h, --help         this help

"cpu" is the process CPU time during a push (all threads): on a busy machine the wall clock
grows while the CPU time does not. FLOPs are the analytic count of the graph's MLP/Linear
layers (rows x in x out x 2) for a steady-state frame of the schedule; GFLOP/s divides it by
the median latency.
exit codes: 0 ok, 1 runtime error, 2 usage error
)";

struct Schedule {
  std::string name;
  bool reuse_pyramid, sequential_init;
  bool refine = false, network = true;
};
const std::vector<Schedule> kSchedules = {{"full", true, true},
                                          {"no-seq", true, false},
                                          {"no-reuse-seq", false, false},
                                          {"refine", true, true, true, true},
                                          {"cv-refine", true, true, true, false}};

struct Scan {
  std::vector<float> points;  // 4 floats a point
  double timestamp;
};

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= s.size()) {
    const std::size_t comma = s.find(',', start);
    const std::size_t end = comma == std::string::npos ? s.size() : comma;
    if (end > start) out.push_back(s.substr(start, end - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(' ', colon + 1));
    }
  }
  return "unknown";
}

/// The 1-minute load average: on a shared machine, a high load explains inflated latencies.
double load_average() {
  std::ifstream in("/proc/loadavg");
  double load = -1;
  in >> load;
  return load;
}

/// CPU time of the whole process, all threads [ms]. Under contention the wall clock of a
/// frame grows while its CPU time does not, so the two together tell work from waiting.
double process_cpu_ms() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  auto ms = [](const timeval& t) {
    return 1e3 * static_cast<double>(t.tv_sec) + 1e-3 * static_cast<double>(t.tv_usec);
  };
  return ms(usage.ru_utime) + ms(usage.ru_stime);
}

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

nlohmann::json stats_json(const dslo::tools::LatencyStats& s) {
  return {{"p50", s.p50}, {"p90", s.p90}, {"p99", s.p99}, {"max", s.max}, {"mean", s.mean}};
}

struct StageSamples {
  std::vector<double> preprocess, pyramid, coarse, level3, level2, level1, level0, refine, total;
  void add(const dslo::StageTimings& t) {
    preprocess.push_back(t.preprocess);
    pyramid.push_back(t.pyramid);
    coarse.push_back(t.coarse);
    level3.push_back(t.level3);
    level2.push_back(t.level2);
    level1.push_back(t.level1);
    level0.push_back(t.level0);
    refine.push_back(t.refine);
    total.push_back(t.total);
  }
  [[nodiscard]] std::vector<std::pair<const char*, const std::vector<double>*>> named() const {
    return {{"preprocess", &preprocess}, {"pyramid", &pyramid}, {"coarse", &coarse},
            {"level3", &level3},         {"level2", &level2},   {"level1", &level1},
            {"level0", &level0},         {"refine", &refine},   {"total", &total}};
  }
};

struct CaseResult {
  std::string schedule;
  int threads = 0;
  dslo::tools::LatencyStats wall_ms;  ///< wall clock around push() [ms]
  dslo::tools::LatencyStats cpu_ms;   ///< process CPU time during push(), all threads [ms]
  StageSamples stages;                ///< FrameResult timings [ms]
  std::size_t not_ok = 0;             ///< timed frames whose status was not kOk
  std::size_t refine_fallbacks = 0;   ///< timed frames whose refinement fell back
  double flops = 0;                   ///< analytic FLOPs of a steady-state frame
};

CaseResult run_case(const std::shared_ptr<const dslo::Model>& model,
                    const Eigen::Isometry3d& T_cam_lidar, const std::vector<Scan>& scans,
                    std::size_t warmup, const Schedule& schedule, int threads, bool deskew) {
  using Clock = std::chrono::steady_clock;
  dslo::OdometryOptions options;
  options.reuse_pyramid = schedule.reuse_pyramid;
  options.sequential_init = schedule.sequential_init;
  options.num_threads = threads;
  options.refine.enabled = schedule.refine;
  options.refine.deskew = deskew;
  if (!schedule.network) options.refine.prior = dslo::RefinePrior::kConstantVelocity;
  dslo::Odometry odometry(model, T_cam_lidar, options);
  CaseResult r;
  r.schedule = schedule.name;
  r.threads = threads;
  r.flops = schedule.network ? dslo::tools::frame_flops(model->config(), options,
                                                        dslo::tools::FrameKind::kSteady)
                                   .total()
                             : 0.0;
  std::vector<double> wall, cpu;
  for (std::size_t i = 0; i < scans.size(); ++i) {
    const Scan& s = scans[i];
    const double cpu0 = process_cpu_ms();
    const auto t0 = Clock::now();
    const dslo::FrameResult result =
        odometry.push(s.points.data(), s.points.size() / 4, 4, s.timestamp);
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    const double cpu_ms = process_cpu_ms() - cpu0;
    if (i < warmup) continue;
    wall.push_back(ms);
    cpu.push_back(cpu_ms);
    r.stages.add(result.timings);
    if (!result.ok()) ++r.not_ok;
    if (dslo::is_fallback(result.refine.status)) ++r.refine_fallbacks;
  }
  r.wall_ms = dslo::tools::latency_stats(wall);
  r.cpu_ms = dslo::tools::latency_stats(cpu);
  return r;
}

int bench_main(int argc, char** argv) {
  using namespace dslo::tools;
  ArgParser parser("dslo_bench", kHelp);
  std::string weights, frames_arg = "100", warmup_arg = "5", threads_arg = "1,2",
                       schedules_arg = "full,no-seq,no-reuse-seq,refine,cv-refine",
                       columns_arg = "1800";
  bool json = false, no_deskew = false;
  parser.option("--weights", &weights);
  parser.option("--frames", &frames_arg);
  parser.option("--warmup", &warmup_arg);
  parser.option("--threads", &threads_arg);
  parser.option("--schedules", &schedules_arg);
  parser.option("--columns", &columns_arg);
  parser.flag("--json", &json);
  parser.flag("--no-deskew", &no_deskew);
  std::vector<std::string> args;
  if (!parser.parse(argc, argv, args, 0, 1)) return 0;
  const auto frames = static_cast<std::size_t>(parse_long("--frames", frames_arg, 1, 1000000));
  const auto warmup = static_cast<std::size_t>(parse_long("--warmup", warmup_arg, 2, 1000000));
  std::vector<int> thread_counts;
  for (const auto& t : split_list(threads_arg)) {
    thread_counts.push_back(static_cast<int>(parse_long("--threads", t, 1, 1024)));
  }
  if (thread_counts.empty()) throw UsageError("--threads: empty list");
  std::vector<Schedule> schedules;
  for (const auto& name : split_list(schedules_arg)) {
    bool found = false;
    for (const auto& s : kSchedules) {
      if (s.name == name) {
        schedules.push_back(s);
        found = true;
      }
    }
    if (!found) throw UsageError("--schedules: unknown schedule '" + name + "'");
  }
  if (schedules.empty()) throw UsageError("--schedules: empty list");

  // Input: every scan in memory before timing.
  const std::size_t needed = warmup + frames;
  std::vector<Scan> scans;
  Eigen::Isometry3d T_cam_lidar;
  std::string input;
  if (!args.empty()) {
    const KittiSequence seq = open_kitti_sequence(args[0]);
    if (seq.scan_paths.size() < needed) {
      throw dslo::Error(args[0] + ": " + std::to_string(seq.scan_paths.size()) +
                        " scans, the benchmark needs warm-up + timed = " + std::to_string(needed));
    }
    for (std::size_t i = 0; i < needed; ++i) {
      Scan s;
      read_velodyne_bin(seq.scan_paths[i], s.points);
      s.timestamp = i < seq.timestamps.size() ? seq.timestamps[i] : 0.1 * static_cast<double>(i);
      scans.push_back(std::move(s));
    }
    T_cam_lidar = seq.T_cam_lidar;
    input = args[0];
  } else {
    SynthOptions o;
    o.frames = static_cast<int>(needed);
    o.columns = static_cast<int>(parse_long("--columns", columns_arg, 8, 100000));
    const SyntheticSequence seq(o);
    for (int i = 0; i < o.frames; ++i) {
      Scan s;
      seq.scan(i, s.points);
      s.timestamp = seq.timestamp(i);
      scans.push_back(std::move(s));
    }
    T_cam_lidar = synthetic_T_cam_lidar();
    input = "synthetic (dslo_synth, 64 beams x " + std::to_string(o.columns) + " columns)";
  }
  double cache_mb = 0, points_mean = 0;
  for (const auto& s : scans) {
    cache_mb += static_cast<double>(s.points.size() * sizeof(float)) / (1024.0 * 1024.0);
    points_mean += static_cast<double>(s.points.size() / 4) / static_cast<double>(scans.size());
  }

  const std::string weights_path =
      weights.empty() ? find_default_model(DSLO_SOURCE_MODELS_DIR) : weights;
  const auto model = dslo::Model::load(weights_path);

  const double load_before = load_average();
  nlohmann::json env = {{"cpu", cpu_model()},
                        {"load_average_1min_before", load_before},
                        {"hardware_threads", std::thread::hardware_concurrency()},
                        {"omp_max_threads", omp_get_max_threads()},
                        {"native_build", static_cast<bool>(DSLO_NATIVE_BUILD)},
                        {"dslo_version", DSLO_VERSION_STRING},
                        {"compiler", __VERSION__},
                        {"model", model->path()},
                        {"model_description", model->description()},
                        {"input", input},
                        {"points_per_scan_mean", points_mean},
                        {"warmup_frames", warmup},
                        {"timed_frames", frames}};
  if (!json) {
    std::printf("dslo_bench %s\n", DSLO_VERSION_STRING);
    std::printf("cpu              %s (%u hardware threads)\n", cpu_model().c_str(),
                std::thread::hardware_concurrency());
    std::printf("build            -march=native %s, %s\n", DSLO_NATIVE_BUILD ? "on" : "off",
                __VERSION__);
    std::printf("model            %s\n", model->path().c_str());
    std::printf("description      %s\n",
                model->description().empty() ? "(none)" : model->description().c_str());
    std::printf("input            %s, %.0f points a scan\n", input.c_str(), points_mean);
    std::printf("frames           %zu warm-up + %zu timed per schedule\n", warmup, frames);
    std::printf("load average     %.2f (1 min, before the runs)\n\n", load_before);
    std::fflush(stdout);
  }

  std::vector<CaseResult> results;
  for (int threads : thread_counts) {
    for (const auto& schedule : schedules) {
      results.push_back(run_case(model, T_cam_lidar, scans, warmup, schedule, threads, !no_deskew));
      if (!json) {
        const auto& r = results.back();
        std::printf(
            "threads %d  %-13s  p50 %7.1f  p90 %7.1f  p99 %7.1f  max %7.1f ms  "
            "cpu p50 %7.1f ms  %6.2f GFLOP/s%s\n",
            threads, r.schedule.c_str(), r.wall_ms.p50, r.wall_ms.p90, r.wall_ms.p99, r.wall_ms.max,
            r.cpu_ms.p50, r.flops / (r.wall_ms.p50 * 1e6),
            (r.not_ok ? "  (" + std::to_string(r.not_ok) + " frames not ok)" : std::string())
                .append(r.refine_fallbacks
                            ? "  (" + std::to_string(r.refine_fallbacks) + " refinement fallbacks)"
                            : std::string())
                .c_str());
        std::fflush(stdout);
      }
    }
  }

  // Ratios against the full schedule at the same thread count.
  auto full_p50 = [&](int threads) {
    for (const auto& r : results)
      if (r.threads == threads && r.schedule == "full") return r.wall_ms.p50;
    return 0.0;
  };
  const double rss = peak_rss_mb();

  if (json) {
    nlohmann::json cases = nlohmann::json::array();
    for (const auto& r : results) {
      nlohmann::json stages;
      for (const auto& [name, samples] : r.stages.named())
        stages[name] = stats_json(latency_stats(*samples));
      const double base = full_p50(r.threads);
      cases.push_back(
          {{"schedule", r.schedule},
           {"threads", r.threads},
           {"latency_ms", stats_json(r.wall_ms)},
           {"cpu_ms", stats_json(r.cpu_ms)},
           {"stages_ms", stages},
           {"frames_not_ok", r.not_ok},
           {"refine_fallbacks", r.refine_fallbacks},
           {"flops_per_frame", r.flops},
           {"gflop_per_s", r.flops / (r.wall_ms.p50 * 1e6)},
           {"p50_over_full", base > 0 ? nlohmann::json(r.wall_ms.p50 / base) : nlohmann::json()}});
    }
    env["load_average_1min_after"] = load_average();
    const nlohmann::json out = {
        {"environment", env}, {"cases", cases}, {"peak_rss_mb", rss}, {"scan_cache_mb", cache_mb}};
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }

  std::printf("\nper stage, p50 / p90 / p99 / max [ms] (FrameResult timings)\n");
  for (const auto& r : results) {
    std::printf("threads %d  %s\n", r.threads, r.schedule.c_str());
    for (const auto& [name, samples] : r.stages.named()) {
      const auto s = latency_stats(*samples);
      std::printf("  %-11s %8.2f %8.2f %8.2f %8.2f\n", name, s.p50, s.p90, s.p99, s.max);
    }
  }
  std::printf("\nschedule ratios (p50 / p50 of full, same thread count)\n");
  for (const auto& r : results) {
    const double base = full_p50(r.threads);
    if (base > 0)
      std::printf("  threads %d  %-13s %.3f\n", r.threads, r.schedule.c_str(),
                  r.wall_ms.p50 / base);
  }
  std::printf("\nFLOPs per steady-state frame (analytic): ");
  for (const auto& s : schedules) {
    for (const auto& r : results) {
      if (r.schedule == s.name) {
        std::printf("%s %.3f G  ", s.name.c_str(), r.flops / 1e9);
        break;
      }
    }
  }
  std::printf("\npeak RSS         %.1f MB (of which scans in memory %.1f MB)\n", rss, cache_mb);
  std::printf("load average     %.2f (1 min, after the runs)\n", load_average());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return dslo::tools::run_tool("dslo_bench", [&] { return bench_main(argc, argv); });
}
