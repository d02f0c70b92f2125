#include "progress.hpp"

#include <cmath>

#include <unistd.h>

namespace dslo::tools {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  const auto s = static_cast<long>(std::lround(seconds));
  char buf[32];
  if (s >= 3600) {
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", s / 3600, (s / 60) % 60, s % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%ld:%02ld", s / 60, s % 60);
  }
  return buf;
}

std::string format_progress(std::size_t done, std::size_t total, double frames_per_s,
                            double last_latency_ms, int bar_width) {
  std::string line;
  char buf[128];
  if (total > 0 && bar_width > 0) {
    const double fraction = std::min(1.0, static_cast<double>(done) / static_cast<double>(total));
    const int filled = static_cast<int>(fraction * bar_width);
    line += '[';
    line += std::string(static_cast<std::size_t>(filled), '#');
    line += std::string(static_cast<std::size_t>(bar_width - filled), '.');
    line += "] ";
  }
  if (total > 0) {
    std::snprintf(buf, sizeof buf, "%zu/%zu", done, total);
  } else {
    std::snprintf(buf, sizeof buf, "%zu", done);
  }
  line += buf;
  const double eta =
      frames_per_s > 0 && total >= done ? static_cast<double>(total - done) / frames_per_s : -1.0;
  std::snprintf(buf, sizeof buf, "  %.1f frames/s", frames_per_s);
  line += buf;
  if (total > 0) line += "  ETA " + format_duration(eta);
  std::snprintf(buf, sizeof buf, "  last %.1f ms", last_latency_ms);
  line += buf;
  return line;
}

Progress::Progress(std::FILE* out, std::size_t total, bool quiet)
    : out_(out),
      total_(total),
      mode_(quiet ? Mode::kQuiet : (::isatty(::fileno(out)) ? Mode::kBar : Mode::kLines)) {}

void Progress::update(std::size_t done, double elapsed_s, double last_ms) {
  if (mode_ == Mode::kQuiet) return;
  const double fps = elapsed_s > 0 ? static_cast<double>(done) / elapsed_s : 0.0;
  const bool last = done == total_;
  if (mode_ == Mode::kBar) {
    // Redraw at most 10 times a second (and always for the last frame).
    if (!last && last_draw_s_ >= 0 && elapsed_s - last_draw_s_ < 0.1) return;
    std::fprintf(out_, "\r%s\033[K", format_progress(done, total_, fps, last_ms).c_str());
  } else {
    // Plain lines for logs: every 100 frames and the last one.
    if (!last && done % 100 != 0) return;
    std::fprintf(out_, "%s\n", format_progress(done, total_, fps, last_ms, 0).c_str());
  }
  last_draw_s_ = elapsed_s;
  std::fflush(out_);
}

void Progress::finish() {
  if (mode_ == Mode::kBar && last_draw_s_ >= 0) std::fputc('\n', out_);
  std::fflush(out_);
}

}  // namespace dslo::tools
