#pragma once
// dslo_run's results folder, one a run (as KISS-ICP writes them):
//   ROOT/NAME_YYYYMMDD_HHMMSS/   NAME: the sequence folder's name; _2, _3, ... when taken
//     settings.json     what ran: sequence, calibration, model, options (before the first frame)
//     poses_kitti.txt   T_world_cur of camera 0, 3x4 row-major, one a frame (frame by frame)
//     poses_tum.txt     timestamp tx ty tz qx qy qz qw, the same poses (frame by frame)
//     frames.csv        frame, timestamp, status, points, latency, the refinement's status,
//                       time, points, matches, inliers, threshold and correction (frame by frame)
//     latency.json      latency statistics of push() and of the refinement (at the end)
//     metrics.json      RTE/RRE, ATE, RPE against the ground truth (at the end, when there is one)
//     summary.txt       the summary dslo_run printed
//   ROOT/latest         a symbolic link to the newest run's folder
#include <string>

#include <nlohmann/json.hpp>

namespace dslo::tools {

class ResultsFolder {
 public:
  /// Creates ROOT (and parents) and a fresh run folder in it, and points ROOT/latest at it
  /// (left alone when ROOT/latest exists and is not a symbolic link). Throws dslo::Error naming
  /// the folder when it cannot be created.
  ResultsFolder(const std::string& root, const std::string& sequence_name);

  [[nodiscard]] const std::string& path() const noexcept { return path_; }
  /// path()/name.
  [[nodiscard]] std::string file(const std::string& name) const;
  /// Writes path()/name; throws dslo::Error naming the file on failure.
  void write_text(const std::string& name, const std::string& text) const;
  void write_json(const std::string& name, const nlohmann::json& json) const;

 private:
  std::string path_;
};

/// The name a sequence folder gives its runs: its own name ("00" for ".../sequences/00/"),
/// "run" when it has none.
std::string sequence_name(const std::string& sequence_dir);

}  // namespace dslo::tools
