#include "results.hpp"

#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>

#include "dslo/error.hpp"

namespace fs = std::filesystem;

namespace dslo::tools {

std::string sequence_name(const std::string& sequence_dir) {
  fs::path dir = fs::absolute(fs::path(sequence_dir)).lexically_normal();
  if (dir.filename().empty()) dir = dir.parent_path();  // "SEQ/" -> "SEQ"
  const std::string name = dir.filename().string();
  return name.empty() ? "run" : name;
}

ResultsFolder::ResultsFolder(const std::string& root, const std::string& name) {
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec || !fs::is_directory(root)) {
    throw Error(root + ": cannot create the results folder (" +
                (ec ? ec.message() : std::string("not a folder")) + ")");
  }
  const std::time_t now = std::time(nullptr);
  std::tm local{};
  localtime_r(&now, &local);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%d_%H%M%S", &local);
  // Two runs in one second get _2, _3, ...: create_directory fails on an existing folder, so
  // two concurrent runs never share one either.
  std::string run = name + "_" + stamp;
  for (int k = 2; !fs::create_directory(fs::path(root) / run, ec); ++k) {
    if (ec || k > 1000) {
      throw Error((fs::path(root) / run).string() + ": cannot create the run's folder (" +
                  (ec ? ec.message() : std::string("taken")) + ")");
    }
    run = name + "_" + stamp + "_" + std::to_string(k);
  }
  path_ = (fs::path(root) / run).string();
  const fs::path latest = fs::path(root) / "latest";
  if (fs::is_symlink(latest, ec) || !fs::exists(fs::symlink_status(latest, ec))) {
    fs::remove(latest, ec);
    fs::create_directory_symlink(run, latest, ec);  // relative: the folder can move
  }
}

std::string ResultsFolder::file(const std::string& name) const {
  return (fs::path(path_) / name).string();
}

void ResultsFolder::write_text(const std::string& name, const std::string& text) const {
  const std::string path = file(name);
  std::ofstream out(path);
  out << text;
  out.flush();
  if (!out) throw Error(path + ": write error");
}

void ResultsFolder::write_json(const std::string& name, const nlohmann::json& json) const {
  write_text(name, json.dump(2) + "\n");
}

}  // namespace dslo::tools
