// dslo_bench [SEQUENCE_DIR]: per-frame latency of dslo::Odometry, the paper's ablation
// schedules side by side, at several thread counts and input sizes N, with per-stage breakdown,
// p99 / p50, the executed FLOP count, the machine's GEMM rate at the frame's own product shapes
// and the frame's time against that bound, peak RSS and the environment.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <omp.h>
#include <sys/resource.h>
#include <nlohmann/json.hpp>

#include "common/cli.hpp"
#include "common/kitti_io.hpp"
#include "common/model_path.hpp"
#include "common/stats.hpp"
#include "dslo/error.hpp"
#include "dslo/model.hpp"
#include "dslo/odometry.hpp"
#include "dslo/version.hpp"
#include "frame_gemms.hpp"
#include "gemm_rate.hpp"
#include "kernels/dense.hpp"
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
  mirror        full with test-time mirror averaging (OdometryOptions::mirror_average: the
                network on every scan and on its mirror; not in the default list)

options:
  --weights FILE     model file (default: as dslo_run)
  --frames N         timed frames per schedule (default 100)
  --warmup W         warm-up frames per schedule, >= 2 (default 5)
  --threads LIST     comma-separated thread counts (default 1,2)
  --schedules LIST   comma-separated subset of full,no-seq,no-reuse-seq,refine,cv-refine,mirror
                     (default: all but mirror)
  --points LIST      comma-separated input sizes N (e.g. 2048,4096,8192,16384): the model's
                     config with every level's size scaled by N / its own N (rounded; every k
                     unchanged), refused with the rule it breaks where the engine cannot run it
                     (default: the model's own N only)
  --columns C        azimuth columns of the synthetic sensor (default 1800)
  --gemm-reps R      timed runs of each product shape for the GEMM bound (default 9)
  --no-gemm          do not measure the GEMM rate (no bound, no ratio)
  --no-deskew        the refine schedules do not de-skew (scans already de-skewed: simulated)
  --json             print the results as JSON
  -h, --help         this help

"cpu" is the process CPU time during a push (all threads): on a busy machine the wall clock
grows while the CPU time does not. p99/p50 is the latency spread (issue 15: <= 1.5).
FLOPs (bench/frame_gemms.hpp) are those of the matrix products a steady-state frame of the
schedule executes, with the first layers split as the engine splits them (per-point parts once
per point): 2 x rows x in x out a product, from the network's layer table and the config's
sizes; bias, activations, gate arithmetic, softmax, max, gathers, kNN and FPS are not counted.
"nominal" is the unsplit count of the layer graph (every layer over its concatenated input).
GFLOP/s divides the executed FLOPs by the median latency. The GEMM bound: every product shape
of the frame run through the engine's own product (kernels::linear: libxsmm's or Eigen's, the
"matrix product" of the build line) with the engine's blocking at the same thread count, 2
warm-up + R timed runs, the median a shape, summed over the frame's products ("GEMM ms"); the
rate is FLOPs / GEMM ms, and p50/bound is the frame's median latency over it (issue 15: <= 1.25).
A second bound runs all the frame's products in one parallel region (the blocks of each split
over the threads, no barrier between products, the median of R runs): at more than one thread
the first pays a fork and join per product, which the frame does not.
exit codes: 0 ok, 1 runtime error, 2 usage error
)";

struct Schedule {
  std::string name;
  bool reuse_pyramid, sequential_init;
  bool refine = false, network = true, mirror = false;
};
const std::vector<Schedule> kSchedules = {{"full", true, true},
                                          {"no-seq", true, false},
                                          {"no-reuse-seq", false, false},
                                          {"refine", true, true, true, true},
                                          {"cv-refine", true, true, true, false},
                                          {"mirror", true, true, false, true, true}};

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
  int points = 0;                        ///< N of the config the case ran
  dslo::tools::LatencyStats wall_ms;     ///< wall clock around push() [ms]
  dslo::tools::LatencyStats cpu_ms;      ///< process CPU time during push(), all threads [ms]
  StageSamples stages;                   ///< FrameResult timings [ms]
  std::size_t not_ok = 0;                ///< timed frames whose status was not kOk
  std::size_t refine_fallbacks = 0;      ///< timed frames whose refinement fell back
  std::vector<dslo::bench::Gemm> gemms;  ///< the products of a steady-state frame (none: cv-refine)
  dslo::bench::GemmFlops flops;          ///< their FLOPs (executed, first layers split)
  double flops_nominal = 0;              ///< the layer graph's unsplit count
  double gemm_ms = -1;                   ///< the products' summed median times; < 0: not measured
  double gemm_region_ms = -1;            ///< all products in one region (GemmTimer::region_ms)
  [[nodiscard]] double gflop_per_s() const { return flops.total() / (wall_ms.p50 * 1e6); }
  [[nodiscard]] double spread() const { return wall_ms.p50 > 0 ? wall_ms.p99 / wall_ms.p50 : 0; }
  [[nodiscard]] bool has_bound() const { return gemm_ms > 0 && flops.total() > 0; }
  [[nodiscard]] double gemm_rate() const { return flops.total() / (gemm_ms * 1e6); }  // GFLOP/s
  [[nodiscard]] double over_bound() const { return wall_ms.p50 / gemm_ms; }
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
  options.mirror_average = schedule.mirror;
  if (!schedule.network) options.refine.prior = dslo::RefinePrior::kConstantVelocity;
  dslo::Odometry odometry(model, T_cam_lidar, options);
  CaseResult r;
  r.schedule = schedule.name;
  r.threads = threads;
  r.points = model->config().num_points;
  if (schedule.network) {
    r.gemms = dslo::bench::frame_gemms(model->config(), options, dslo::bench::FrameKind::kSteady);
    r.flops = dslo::bench::sum_flops(r.gemms);
    r.flops_nominal = dslo::bench::sum_flops(dslo::bench::frame_gemms(
                                                 model->config(), options,
                                                 dslo::bench::FrameKind::kSteady, /*split=*/false))
                          .total();
  }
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

/// `value` with `decimals` digits after the point.
std::string fixed(double value, int decimals) {
  char text[64];
  std::snprintf(text, sizeof text, "%.*f", decimals, value);
  return text;
}

/// "2048/1024/256/64": the level sizes of a config.
std::string level_sizes(const dslo::ModelConfig& c) {
  std::string s;
  for (std::size_t l = 0; l < 4; ++l) s += (l ? "/" : "") + std::to_string(c.levels[l].points);
  return s;
}

/// The model of `path` with its config replaced by `config` (the weights do not depend on the
/// sizes: docs/layer_graph.md): the file is copied to a temporary one whose `dslo_config`
/// metadata says N and the level sizes of `config`, loaded (so the engine checks it as any file),
/// and removed. The data section, and with it the checksum, is unchanged.
std::shared_ptr<const dslo::Model> load_with_config(const std::string& path,
                                                    const dslo::ModelConfig& config) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw dslo::Error(path + ": cannot open the weights file");
  unsigned char len_bytes[8];
  in.read(reinterpret_cast<char*>(len_bytes), 8);
  std::uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | len_bytes[i];
  if (!in || header_len > 100000000) throw dslo::Error(path + ": not a safetensors file");
  std::string header_text(header_len, '\0');
  in.read(header_text.data(), static_cast<std::streamsize>(header_len));
  std::string data;
  char chunk[1 << 16];
  while (in.read(chunk, sizeof chunk) || in.gcount() > 0)
    data.append(chunk, static_cast<std::size_t>(in.gcount()));
  nlohmann::ordered_json header = nlohmann::ordered_json::parse(header_text);
  auto& meta = header.at("__metadata__");
  auto cfg = nlohmann::ordered_json::parse(meta.at("dslo_config").get<std::string>());
  cfg["num_points"] = config.num_points;
  for (std::size_t l = 0; l < 4; ++l) cfg["levels"][l]["points"] = config.levels[l].points;
  meta["dslo_config"] = cfg.dump();
  std::string text = header.dump();
  while ((8 + text.size()) % 64 != 0) text.push_back(' ');  // weights_format.md: aligned data
  const std::filesystem::path tmp =
      std::filesystem::temp_directory_path() / ("dslo_bench_" + std::to_string(::getpid()) + "_N" +
                                                std::to_string(config.num_points) + ".safetensors");
  {
    std::ofstream out(tmp, std::ios::binary);
    const std::uint64_t n = text.size();
    for (int i = 0; i < 8; ++i) out.put(static_cast<char>((n >> (8 * i)) & 0xff));
    out << text << data;
    if (!out) throw dslo::Error(tmp.string() + ": cannot write the scaled weights file");
  }
  std::shared_ptr<const dslo::Model> model;
  try {
    model = dslo::Model::load(tmp.string());
  } catch (...) {
    std::filesystem::remove(tmp);
    throw;
  }
  std::filesystem::remove(tmp);
  return model;
}

int bench_main(int argc, char** argv) {
  using namespace dslo::tools;
  ArgParser parser("dslo_bench", kHelp);
  std::string weights, frames_arg = "100", warmup_arg = "5", threads_arg = "1,2",
                       schedules_arg = "full,no-seq,no-reuse-seq,refine,cv-refine",
                       columns_arg = "1800", points_arg, gemm_reps_arg = "9";
  bool json = false, no_deskew = false, no_gemm = false;
  parser.option("--weights", &weights);
  parser.option("--frames", &frames_arg);
  parser.option("--warmup", &warmup_arg);
  parser.option("--threads", &threads_arg);
  parser.option("--schedules", &schedules_arg);
  parser.option("--points", &points_arg);
  parser.option("--columns", &columns_arg);
  parser.option("--gemm-reps", &gemm_reps_arg);
  parser.flag("--no-gemm", &no_gemm);
  parser.flag("--json", &json);
  parser.flag("--no-deskew", &no_deskew);
  std::vector<std::string> args;
  if (!parser.parse(argc, argv, args, 0, 1)) return 0;
  const auto frames = static_cast<std::size_t>(parse_long("--frames", frames_arg, 1, 1000000));
  const auto warmup = static_cast<std::size_t>(parse_long("--warmup", warmup_arg, 2, 1000000));
  const int gemm_reps = static_cast<int>(parse_long("--gemm-reps", gemm_reps_arg, 1, 10000));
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
  std::vector<int> point_counts;  // empty: the model's own N
  for (const auto& p : split_list(points_arg))
    point_counts.push_back(static_cast<int>(parse_long("--points", p, 1, 1 << 30)));
  if (!points_arg.empty() && point_counts.empty()) throw UsageError("--points: empty list");

  // The model(s), before the scans: a size the engine refuses fails before any work.
  const std::string weights_path =
      weights.empty() ? find_default_model(DSLO_SOURCE_MODELS_DIR) : weights;
  const auto model = dslo::Model::load(weights_path);
  std::vector<std::shared_ptr<const dslo::Model>> models;
  if (point_counts.empty()) {
    models.push_back(model);
  } else {
    for (const int n : point_counts) {
      const dslo::ModelConfig scaled = dslo::bench::scaled_config(model->config(), n);
      models.push_back(n == model->config().num_points ? model
                                                       : load_with_config(weights_path, scaled));
    }
  }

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

  const double load_before = load_average();
  nlohmann::json env = {{"cpu", cpu_model()},
                        {"load_average_1min_before", load_before},
                        {"hardware_threads", std::thread::hardware_concurrency()},
                        {"omp_max_threads", omp_get_max_threads()},
                        {"native_build", static_cast<bool>(DSLO_NATIVE_BUILD)},
                        {"dslo_version", DSLO_VERSION_STRING},
                        {"compiler", __VERSION__},
                        {"product", dslo::kernels::product_library()},
                        {"model", model->path()},
                        {"model_description", model->description()},
                        {"model_num_points", model->config().num_points},
                        {"input", input},
                        {"points_per_scan_mean", points_mean},
                        {"warmup_frames", warmup},
                        {"timed_frames", frames},
                        {"gemm_reps", no_gemm ? 0 : gemm_reps}};
  if (!json) {
    std::printf("dslo_bench %s\n", DSLO_VERSION_STRING);
    std::printf("cpu              %s (%u hardware threads)\n", cpu_model().c_str(),
                std::thread::hardware_concurrency());
    std::printf("build            -march=native %s, %s, matrix product %s\n",
                DSLO_NATIVE_BUILD ? "on" : "off", __VERSION__, dslo::kernels::product_library());
    std::printf("model            %s\n", model->path().c_str());
    std::printf("description      %s\n",
                model->description().empty() ? "(none)" : model->description().c_str());
    for (const auto& m : models)
      std::printf("config           N = %d, levels %s%s\n", m->config().num_points,
                  level_sizes(m->config()).c_str(),
                  m == model ? " (the model's own)" : " (scaled from the model's, --points)");
    std::printf("input            %s, %.0f points a scan\n", input.c_str(), points_mean);
    std::printf("frames           %zu warm-up + %zu timed per schedule\n", warmup, frames);
    std::printf("load average     %.2f (1 min, before the runs)\n\n", load_before);
    std::fflush(stdout);
  }

  std::vector<CaseResult> results;
  double gemm_spent_ms = 0;
  for (const auto& m : models) {
    for (int threads : thread_counts) {
      dslo::bench::GemmTimer timer(threads, 2, gemm_reps);
      for (const auto& schedule : schedules) {
        results.push_back(run_case(m, T_cam_lidar, scans, warmup, schedule, threads, !no_deskew));
        auto& r = results.back();
        // The bound right after the frames, at the same thread count (the machine is noisy).
        if (!no_gemm && !r.gemms.empty()) {
          r.gemm_ms = timer.frame_ms(r.gemms);
          r.gemm_region_ms = timer.region_ms(r.gemms);
        }
        if (!json) {
          const std::string bound = r.has_bound() ? "  bound " + fixed(r.gemm_ms, 1) +
                                                        " ms, p50/bound " + fixed(r.over_bound(), 2)
                                                  : std::string();
          std::printf(
              "N %5d  threads %d  %-13s  p50 %7.1f  p90 %7.1f  p99 %7.1f  max %7.1f ms  "
              "p99/p50 %.2f  cpu p50 %7.1f ms  %6.2f GFLOP/s%s%s\n",
              r.points, threads, r.schedule.c_str(), r.wall_ms.p50, r.wall_ms.p90, r.wall_ms.p99,
              r.wall_ms.max, r.spread(), r.cpu_ms.p50, r.gflop_per_s(), bound.c_str(),
              (r.not_ok ? "  (" + std::to_string(r.not_ok) + " frames not ok)" : std::string())
                  .append(r.refine_fallbacks ? "  (" + std::to_string(r.refine_fallbacks) +
                                                   " refinement fallbacks)"
                                             : std::string())
                  .c_str());
          std::fflush(stdout);
        }
      }
      gemm_spent_ms += timer.spent_ms();
    }
  }

  // Ratios against the full schedule at the same thread count and N.
  auto full_p50 = [&](const CaseResult& c) {
    for (const auto& r : results)
      if (r.threads == c.threads && r.points == c.points && r.schedule == "full")
        return r.wall_ms.p50;
    return 0.0;
  };
  const double rss = peak_rss_mb();

  if (json) {
    nlohmann::json cases = nlohmann::json::array();
    for (const auto& r : results) {
      nlohmann::json stages;
      for (const auto& [name, samples] : r.stages.named())
        stages[name] = stats_json(latency_stats(*samples));
      const double base = full_p50(r);
      nlohmann::json gemm;  // null: not measured
      if (r.has_bound())
        gemm = {{"gemm_ms", r.gemm_ms},
                {"gemm_gflop_per_s", r.gemm_rate()},
                {"bound_ms", r.gemm_ms},
                {"p50_over_bound", r.over_bound()},
                {"one_region_ms", r.gemm_region_ms},
                {"p50_over_one_region", r.wall_ms.p50 / r.gemm_region_ms}};
      cases.push_back(
          {{"schedule", r.schedule},
           {"threads", r.threads},
           {"points", r.points},
           {"latency_ms", stats_json(r.wall_ms)},
           {"p99_over_p50", r.spread()},
           {"cpu_ms", stats_json(r.cpu_ms)},
           {"stages_ms", stages},
           {"frames_not_ok", r.not_ok},
           {"refine_fallbacks", r.refine_fallbacks},
           {"flops_per_frame", r.flops.total()},
           {"flops_by_stage",
            {{"pyramid", r.flops.pyramid},
             {"coarse", r.flops.coarse},
             {"level3", r.flops.level3},
             {"level2", r.flops.level2},
             {"level1", r.flops.level1},
             {"level0", r.flops.level0}}},
           {"flops_nominal_unsplit", r.flops_nominal},
           {"gemm_products", r.gemms.size()},
           {"gflop_per_s", r.gflop_per_s()},
           {"gemm_bound", gemm},
           {"p50_over_full", base > 0 ? nlohmann::json(r.wall_ms.p50 / base) : nlohmann::json()}});
    }
    env["load_average_1min_after"] = load_average();
    env["gemm_timing_s"] = gemm_spent_ms / 1e3;
    const nlohmann::json out = {
        {"environment", env}, {"cases", cases}, {"peak_rss_mb", rss}, {"scan_cache_mb", cache_mb}};
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }

  std::printf("\nper stage, p50 / p90 / p99 / max [ms] (FrameResult timings)\n");
  for (const auto& r : results) {
    std::printf("N %d  threads %d  %s\n", r.points, r.threads, r.schedule.c_str());
    for (const auto& [name, samples] : r.stages.named()) {
      const auto s = latency_stats(*samples);
      std::printf("  %-11s %8.2f %8.2f %8.2f %8.2f\n", name, s.p50, s.p90, s.p99, s.max);
    }
  }
  std::printf("\nschedule ratios (p50 / p50 of full, same thread count and N)\n");
  for (const auto& r : results) {
    const double base = full_p50(r);
    if (base > 0)
      std::printf("  N %5d  threads %d  %-13s %.3f\n", r.points, r.threads, r.schedule.c_str(),
                  r.wall_ms.p50 / base);
  }
  std::printf(
      "\nFLOPs per steady-state frame [GFLOP]: the matrix products as executed (first layers\n"
      "split; 1 multiply-add = 2 FLOP; bias, activations, softmax, max, gathers, kNN, FPS not\n"
      "counted), by stage; nominal = the layer graph unsplit\n");
  for (const auto& r : results) {
    if (r.threads != results.front().threads || r.gemms.empty()) continue;  // same for any count
    const auto& f = r.flops;
    std::printf(
        "  N %5d  %-13s %7.3f executed (pyramid %.3f, coarse %.3f, level3 %.3f, level2 %.3f, "
        "level1 %.3f, level0 %.3f; %zu products)  nominal %.3f\n",
        r.points, r.schedule.c_str(), f.total() / 1e9, f.pyramid / 1e9, f.coarse / 1e9,
        f.level3 / 1e9, f.level2 / 1e9, f.level1 / 1e9, f.level0 / 1e9, r.gemms.size(),
        r.flops_nominal / 1e9);
  }
  if (!no_gemm) {
    std::printf(
        "\nGEMM bound: the frame's products at their own shapes through kernels::linear (%s),\n"
        "the engine's blocking, same threads; 2 warm-up + %d timed runs a shape, medians summed\n"
        "(timing took %.1f s in all)\n",
        dslo::kernels::product_library(), gemm_reps, gemm_spent_ms / 1e3);
    // One line a case: the frame's FLOPs over the bound's time, and the frame's p50 over it.
    auto print_bound = [](const CaseResult& r, double bound_ms) {
      std::printf(
          "  N %5d  threads %d  %-13s %7.3f GFLOP  GEMM %7.2f ms = %6.1f GFLOP/s  "
          "p50 %7.1f ms  p50/bound %.2f\n",
          r.points, r.threads, r.schedule.c_str(), r.flops.total() / 1e9, bound_ms,
          r.flops.total() / (bound_ms * 1e6), r.wall_ms.p50, r.wall_ms.p50 / bound_ms);
    };
    for (const auto& r : results)
      if (r.has_bound()) print_bound(r, r.gemm_ms);
    std::printf(
        "the same products in one parallel region (as the frame's stages run them: no fork and\n"
        "join a product; the blocks split over the team, no barrier between products), median\n");
    for (const auto& r : results)
      if (r.has_bound() && r.gemm_region_ms > 0) print_bound(r, r.gemm_region_ms);
  }
  std::printf("\nlatency spread (issue 15: p99 <= 1.5 x p50)\n");
  for (const auto& r : results)
    std::printf("  N %5d  threads %d  %-13s p50 %7.1f  p99 %7.1f ms  p99/p50 %.2f\n", r.points,
                r.threads, r.schedule.c_str(), r.wall_ms.p50, r.wall_ms.p99, r.spread());
  if (models.size() > 1) {
    std::printf("\nscaling (p50 [ms] by N; x = p50 / p50 at the previous N)\n");
    std::printf("  %-13s %7s %6s %7s %8s %8s %7s %6s %7s %8s %6s\n", "schedule", "threads", "N",
                "GFLOP", "p50", "p99", "p99/p50", "x", "cpu p50", "bound", "p50/b");
    for (const auto& s : schedules)
      for (int threads : thread_counts) {
        double prev = 0;
        for (const auto& r : results) {
          if (r.schedule != s.name || r.threads != threads) continue;
          std::printf("  %-13s %7d %6d %7.3f %8.1f %8.1f %7.2f %6s %7.1f %8s %6s\n", s.name.c_str(),
                      threads, r.points, r.flops.total() / 1e9, r.wall_ms.p50, r.wall_ms.p99,
                      r.spread(), prev > 0 ? fixed(r.wall_ms.p50 / prev, 2).c_str() : "-",
                      r.cpu_ms.p50, r.has_bound() ? fixed(r.gemm_ms, 1).c_str() : "-",
                      r.has_bound() ? fixed(r.over_bound(), 2).c_str() : "-");
          prev = r.wall_ms.p50;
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
