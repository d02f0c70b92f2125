// dslo_soak: many frames through one dslo::Odometry stream (issue 10, "Soak"). The synthetic
// sequence (tools/synth) is generated once and traversed forward and back again and again
// (every turn-around is a reversal of the motion, an abrupt but plausible change), with
// timestamps 0.1 s apart. Reports the process RSS after the warm-up and at the end, sampled
// along the way, the latency of the first and the last window of frames and its trend, and the
// frames by status.
//   dslo_soak [--weights FILE] [--frames N] [--warmup W] [--loop L] [--columns C] [--threads T]
//             [--refine] [--check]
// --refine: with the scan-to-map refinement after the network (docs/refinement.md; no de-skew,
// the synthetic scans are instantaneous); its statuses are counted too.
// --check: exit 1 if the RSS grew after the warm-up (by more than 1 MiB), a push() after it
// changed the C heap in use at all, or a frame other than the first and the turn-arounds was not
// ok; the latency is reported, never checked (a shared machine's noise is larger than any trend
// worth failing on).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include <fcntl.h>
#include <malloc.h>
#include <unistd.h>

#include "dslo/dslo.hpp"
#include "synth/synth.hpp"

namespace {

// Resident set size [KiB], from /proc/self/statm read into a stack buffer (no allocation).
long rss_kib() {
  const int fd = open("/proc/self/statm", O_RDONLY);
  if (fd < 0) return -1;
  char text[128];
  const ssize_t n = read(fd, text, sizeof text - 1);
  close(fd);
  if (n <= 0) return -1;
  text[n] = '\0';
  long size_pages = 0, resident_pages = 0;
  if (std::sscanf(text, "%ld %ld", &size_pages, &resident_pages) != 2) return -1;
  return resident_pages * (sysconf(_SC_PAGESIZE) / 1024);
}

// Bytes the C heap has handed out and not taken back (glibc's counters: arena and mmap blocks).
long heap_in_use() {
  const struct mallinfo2 m = mallinfo2();
  return static_cast<long>(m.uordblks + m.hblkhd);
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// Least-squares slope of y over its index [y units per 1000 frames].
double slope_per_1000(const std::vector<double>& y) {
  const double n = static_cast<double>(y.size());
  if (n < 2) return 0;
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < y.size(); ++i) {
    const double x = static_cast<double>(i);
    sx += x;
    sy += y[i];
    sxx += x * x;
    sxy += x * y[i];
  }
  return 1000.0 * (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

}  // namespace

int main(int argc, char** argv) {
  std::string weights = std::string(DSLO_MODELS_DIR) + "/dslo_default.safetensors";
  long frames = 10000, warmup = 100, loop = 60, columns = 512, threads = 2;
  bool check = false, refine = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "dslo_soak: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--weights")
      weights = value();
    else if (a == "--frames")
      frames = std::stol(value());
    else if (a == "--warmup")
      warmup = std::stol(value());
    else if (a == "--loop")
      loop = std::stol(value());
    else if (a == "--columns")
      columns = std::stol(value());
    else if (a == "--threads")
      threads = std::stol(value());
    else if (a == "--check")
      check = true;
    else if (a == "--refine")
      refine = true;
    else {
      std::fprintf(stderr,
                   "usage: dslo_soak [--weights F] [--frames N] [--warmup W] [--loop L] "
                   "[--columns C] [--threads T] [--refine] [--check]\n");
      return 2;
    }
  }
  if (frames <= warmup || loop < 2) {
    std::fprintf(stderr, "dslo_soak: need frames > warmup and loop >= 2\n");
    return 2;
  }

  dslo::tools::SynthOptions options;
  options.frames = static_cast<int>(loop);
  options.columns = static_cast<int>(columns);
  const dslo::tools::SyntheticSequence sequence(options);
  std::vector<std::vector<float>> scans(static_cast<std::size_t>(loop));
  for (int t = 0; t < loop; ++t) sequence.scan(t, scans[static_cast<std::size_t>(t)]);

  const auto model = dslo::Model::load(weights);
  dslo::OdometryOptions odometry_options;
  odometry_options.num_threads = static_cast<int>(threads);
  odometry_options.refine.enabled = refine;
  odometry_options.refine.deskew = false;
  dslo::Odometry odometry(model, dslo::tools::synthetic_T_cam_lidar(), odometry_options);

  std::printf(
      "soak: %s, %ld frames (warm-up %ld), a %ld-frame synthetic sequence forward and "
      "back, %ld columns, %ld thread(s)%s\n",
      model->path().c_str(), frames, warmup, loop, columns, threads,
      refine ? ", with the refinement" : "");
  std::map<std::string, long> by_status;
  std::vector<double> latency;                        // after the warm-up [ms]
  latency.reserve(static_cast<std::size_t>(frames));  // the heap check sees the stream only
  long rss_warm = 0, rss_max = 0, unexpected = 0, heap_growth = 0;
  const long period = 2 * (loop - 1);
  for (long i = 0; i < frames; ++i) {
    const long phase = i % period;
    const long t = phase < loop ? phase : period - phase;  // 0, 1, ..., L-1, L-2, ..., 1, 0, ...
    const auto& scan = scans[static_cast<std::size_t>(t)];
    const long heap_before = i > warmup ? heap_in_use() : 0;
    const auto start = std::chrono::steady_clock::now();
    const dslo::FrameResult r =
        odometry.push(scan.data(), scan.size() / 4, 4, 0.1 * static_cast<double>(i));
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    if (i > warmup) heap_growth += heap_in_use() - heap_before;  // push() alone
    ++by_status[dslo::to_string(r.status)];
    if (refine) ++by_status[std::string("refine:") + dslo::to_string(r.refine.status)];
    // The motion reverses at phases L and 1; the frame after a reversal starts from the old
    // motion's sequential pose.
    const bool turn = phase == loop || phase == loop + 1 || phase == 1 || phase == 2;
    if (!r.ok() && i > 0 && !turn) ++unexpected;
    if (i == warmup) rss_warm = rss_kib();
    if (i >= warmup) {
      latency.push_back(ms);
      rss_max = std::max(rss_max, rss_kib());
    }
    if (i > 0 && (i % 1000 == 0 || i == frames - 1))
      std::printf("  frame %6ld  rss %7.1f MiB  latency median of the last 100 %6.1f ms\n", i,
                  static_cast<double>(rss_kib()) / 1024,
                  median(std::vector<double>(
                      latency.end() - std::min<std::ptrdiff_t>(
                                          100, static_cast<std::ptrdiff_t>(latency.size())),
                      latency.end())));
  }
  const long rss_end = rss_kib();

  const std::size_t window = std::min<std::size_t>(1000, latency.size() / 2);
  const double first = median(
      std::vector<double>(latency.begin(), latency.begin() + static_cast<std::ptrdiff_t>(window)));
  const double last = median(
      std::vector<double>(latency.end() - static_cast<std::ptrdiff_t>(window), latency.end()));
  std::printf(
      "rss            %.1f MiB after the warm-up (frame %ld), %.1f MiB at the end, %.1f MiB "
      "at most (growth %+ld KiB)\n",
      static_cast<double>(rss_warm) / 1024, warmup, static_cast<double>(rss_end) / 1024,
      static_cast<double>(rss_max) / 1024, rss_end - rss_warm);
  std::printf("heap in use    %+ld bytes over the %ld pushes after the warm-up\n", heap_growth,
              frames - warmup - 1);
  std::printf(
      "latency        median %.2f ms over the first %zu frames after the warm-up, %.2f ms "
      "over the last %zu; trend %+.3f ms per 1000 frames (least squares)\n",
      first, window, last, window, slope_per_1000(latency));
  std::printf("statuses      ");
  for (const auto& [status, n] : by_status) std::printf(" %s %ld", status.c_str(), n);
  std::printf(" (%ld unexpected: not ok away from the first frame and the turn-arounds)\n",
              unexpected);
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  // A sanitizer's allocator keeps freed blocks in quarantine and its stack-use-after-return
  // check allocates fake frames: RSS is no measure of the program's memory there.
  const bool rss_meaningful = false;
  std::printf("rss            not checked: a sanitizer build\n");
#else
  const bool rss_meaningful = true;
#endif
  const bool rss_grew =
      (rss_meaningful && (rss_end - rss_warm > 1024 || rss_max - rss_warm > 1024)) ||
      heap_growth != 0;
  if (check && (rss_grew || unexpected > 0)) {
    std::printf("soak: FAILED (RSS or heap grew after the warm-up, or unexpected statuses)\n");
    return 1;
  }
  return 0;
}
