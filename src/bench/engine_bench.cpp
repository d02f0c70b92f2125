// dslo_engine_bench: per-stage latency of dslo::Odometry on a synthetic scene, for the full
// schedule (pyramid reuse + sequential init) and with both off, side by side, at each thread count.
//   dslo_engine_bench WEIGHTS [--frames 30] [--warmup 3] [--points 40000] [--threads 1,2]
// Prints the environment, then p50 / p90 / max per stage [ms] over the measured frames (wall
// time), and the process CPU time of a whole push() (see cpu_ms()).
#include <time.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <omp.h>

#include "bench/synthetic_scene.hpp"
#include "dslo/dslo.hpp"

namespace {

struct Series {
  std::vector<double> preprocess, pyramid, coarse, level3, level2, level1, level0, total;
  std::vector<double> cpu;  ///< process CPU time of the push() [ms], all threads together
};

// Process CPU time [ms]: on a busy machine the wall time includes waiting for a core, the CPU
// time does not (with one thread it is the latency an idle machine would see, caches aside).
double cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const auto i = static_cast<std::size_t>(p * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  return "unknown";
}

Series run(const std::shared_ptr<const dslo::Model>& model, const std::vector<std::vector<float>>& scans, int warmup,
           dslo::OdometryOptions options) {
  dslo::Odometry odom(model, dslo::bench::kitti_tr_00(), options);
  Series s;
  for (std::size_t t = 0; t < scans.size(); ++t) {
    const double cpu_before = cpu_ms();
    const dslo::FrameResult r = odom.push(scans[t].data(), scans[t].size() / 4, 4, 0.1 * static_cast<double>(t));
    const double cpu = cpu_ms() - cpu_before;
    if (!r.ok()) {
      if (t == 0) continue;
      std::fprintf(stderr, "frame %zu: status %s\n", t, dslo::to_string(r.status));
      std::exit(1);
    }
    if (static_cast<int>(t) <= warmup) continue;  // frame 0 only fills the cache; then warm-up
    s.preprocess.push_back(r.timings.preprocess);
    s.pyramid.push_back(r.timings.pyramid);
    s.coarse.push_back(r.timings.coarse);
    s.level3.push_back(r.timings.level3);
    s.level2.push_back(r.timings.level2);
    s.level1.push_back(r.timings.level1);
    s.level0.push_back(r.timings.level0);
    s.total.push_back(r.timings.total);
    s.cpu.push_back(cpu);
  }
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s WEIGHTS [--frames 30] [--warmup 3] [--points 40000] [--threads 1,2]\n", argv[0]);
    return 2;
  }
  const std::string weights = argv[1];
  int frames = 30, warmup = 3, points = 40000;
  std::vector<int> threads = {1, 2};
  for (int i = 2; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--frames")) frames = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--warmup")) warmup = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--points")) points = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--threads")) {
      threads.clear();
      std::stringstream list(argv[i + 1]);
      for (std::string item; std::getline(list, item, ',');) threads.push_back(std::atoi(item.c_str()));
    }
  }
  const auto model = dslo::Model::load(weights);
  std::vector<std::vector<float>> scans;
  for (int t = 0; t < 1 + warmup + frames; ++t) scans.push_back(dslo::bench::synthetic_scan(t, points));

  std::printf("dslo_engine_bench  libdslo %s  native=%d\n", DSLO_VERSION_STRING, DSLO_NATIVE_BUILD);
  std::printf("cpu: %s, %u hardware threads, omp_get_max_threads %d\n", cpu_model().c_str(),
              std::thread::hardware_concurrency(), omp_get_max_threads());
  double load[3] = {0, 0, 0};
  if (getloadavg(load, 3) == 3) std::printf("load average at start: %.2f %.2f %.2f (other work on this machine)\n", load[0], load[1], load[2]);
  std::printf("weights: %s\nN = %d, scan %d points, frames: 1 cache + %d warm-up + %d measured\n", weights.c_str(),
              model->config().num_points, points, warmup, frames);
  for (int nt : threads) {
    dslo::OdometryOptions full, off;
    full.num_threads = off.num_threads = nt;
    off.reuse_pyramid = false;
    off.sequential_init = false;
    const Series a = run(model, scans, warmup, full);
    const Series b = run(model, scans, warmup, off);
    std::printf("\n== %d thread(s): p50 / p90 / max [ms]\n", nt);
    std::printf("%-11s | %-26s | %-26s\n", "stage", "full (reuse + seq. init)", "reuse off, coarse every pair");
    auto row = [](const char* name, const std::vector<double>& x, const std::vector<double>& y) {
      std::printf("%-11s | %7.2f %7.2f %7.2f    | %7.2f %7.2f %7.2f\n", name, percentile(x, 0.5), percentile(x, 0.9),
                  percentile(x, 1.0), percentile(y, 0.5), percentile(y, 0.9), percentile(y, 1.0));
    };
    row("preprocess", a.preprocess, b.preprocess);
    row("pyramid", a.pyramid, b.pyramid);
    row("coarse", a.coarse, b.coarse);
    row("level3", a.level3, b.level3);
    row("level2", a.level2, b.level2);
    row("level1", a.level1, b.level1);
    row("level0", a.level0, b.level0);
    row("total", a.total, b.total);
    row("cpu time", a.cpu, b.cpu);
    const double saving = percentile(b.total, 0.5) - percentile(a.total, 0.5);
    std::printf("saving of the full schedule (median total): %.2f ms (%.1f %%)\n", saving,
                100.0 * saving / percentile(b.total, 0.5));
  }
  return 0;
}
