#include "model_path.hpp"

#include <filesystem>

#include "dslo/error.hpp"

namespace fs = std::filesystem;

namespace dslo::tools {

std::string executable_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);  // Linux
  return ec ? std::string() : exe.parent_path().string();
}

std::vector<std::string> default_model_candidates(const std::string& source_models_dir) {
  // An installed tool finds the installed model first (PREFIX/bin -> PREFIX/share/dslo); a tool
  // in a build tree has no share/dslo beside it and finds its source tree's models/.
  std::vector<std::string> candidates;
  const std::string exe_dir = executable_dir();
  if (!exe_dir.empty()) {
    candidates.push_back(
        (fs::path(exe_dir).parent_path() / "share" / "dslo" / kDefaultModelName).string());
    candidates.push_back((fs::path(exe_dir) / kDefaultModelName).string());
  }
  if (!source_models_dir.empty()) {
    candidates.push_back((fs::path(source_models_dir) / kDefaultModelName).string());
  }
  return candidates;
}

std::string find_default_model(const std::string& source_models_dir) {
  const auto candidates = default_model_candidates(source_models_dir);
  std::error_code ec;
  for (const auto& c : candidates) {
    if (fs::is_regular_file(c, ec)) return c;
  }
  std::string tried;
  for (const auto& c : candidates) tried += "\n  " + c;
  throw Error("no default model found (tried:" + tried + "); pass --weights FILE");
}

}  // namespace dslo::tools
