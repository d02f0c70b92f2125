#pragma once
// The DSLO weights file (weights_format.md, format version 1): a safetensors file whose metadata
// carries the format name, version, CRC-32 and model config. read_weights_file() runs every check
// of weights_format.md "What a reader checks", in that order, and returns the config and the
// tensors repacked into one float buffer.
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "dslo/config.hpp"

namespace dslo::weights {

/// The newest format version this library reads.
constexpr int kFormatVersion = 1;
/// Largest header accepted [bytes] (weights_format.md check 1).
constexpr std::uint64_t kMaxHeaderBytes = 100000000;
/// The data section starts at a multiple of this [bytes] (check 2).
constexpr std::uint64_t kDataAlignment = 64;

struct TensorSlice {
  std::size_t offset = 0;  ///< first float inside WeightsFile::values
  std::vector<std::int64_t> shape;
};

struct WeightsFile {
  std::string path;
  ModelConfig config;
  std::string description;                     ///< "dslo_description", "" if absent
  std::vector<float> values;                   ///< every tensor, back to back
  std::map<std::string, TensorSlice> tensors;  ///< by canonical name

  /// The tensor `name` with exactly `shape`, or a dslo::Error naming the file and the mismatch.
  [[nodiscard]] const float* get(const std::string& name, std::initializer_list<std::int64_t> shape) const;
};

/// Reads and validates `path`. Throws dslo::Error naming the file and the first problem found.
WeightsFile read_weights_file(const std::string& path);

/// Parses and validates the `dslo_config` JSON text (exact keys and types, validity rule).
/// Throws dslo::Error("config: ...").
ModelConfig parse_config(const std::string& json_text);

}  // namespace dslo::weights
