#pragma once
// Progress reporting for long runs: a one-line bar redrawn in place on a terminal, plain
// lines now and then otherwise (logs, CI), nothing with --quiet.
#include <cstdio>
#include <string>

namespace dslo::tools {

/// "[#########...........]  123/4541  12.3 frames/s  ETA 5:59  last 81.2 ms" (`bar_width`
/// characters between the brackets). `total` 0 means unknown (no bar, no ETA).
std::string format_progress(std::size_t done, std::size_t total, double frames_per_s,
                            double last_latency_ms, int bar_width = 30);

/// "m:ss" or "h:mm:ss"; "--:--" for a negative or non-finite input [s].
std::string format_duration(double seconds);

class Progress {
 public:
  enum class Mode { kQuiet, kLines, kBar };
  /// kBar when `out` is a terminal, kLines otherwise; kQuiet when `quiet`.
  Progress(std::FILE* out, std::size_t total, bool quiet);

  /// Call after each frame; `elapsed_s` since the start, `last_ms` the frame's latency.
  void update(std::size_t done, double elapsed_s, double last_ms);
  /// Ends the bar's line.
  void finish();
  [[nodiscard]] Mode mode() const noexcept { return mode_; }

 private:
  std::FILE* out_;
  std::size_t total_;
  Mode mode_;
  double last_draw_s_ = -1;
};

}  // namespace dslo::tools
