#pragma once
// Where the tools find the default model when no --weights is given.
#include <string>
#include <vector>

namespace dslo::tools {

/// The default model's file name.
inline constexpr const char* kDefaultModelName = "dslo_default.safetensors";

/// Candidate paths in the order tried: `source_models_dir`/dslo_default.safetensors (the source
/// tree's models/ folder, fixed at configure time), then next to the running executable:
/// EXE_DIR/dslo_default.safetensors and EXE_DIR/../share/dslo/dslo_default.safetensors.
std::vector<std::string> default_model_candidates(const std::string& source_models_dir);

/// The first existing candidate; throws dslo::Error listing every path tried when none exists.
std::string find_default_model(const std::string& source_models_dir);

/// Directory of the running executable ("" when it cannot be told).
std::string executable_dir();

}  // namespace dslo::tools
