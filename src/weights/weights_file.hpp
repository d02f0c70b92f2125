#pragma once
// The DSLO weights file (weights_format.md, format version 1): a safetensors file whose metadata
// carries the format name, version, CRC-32 and model config. read_weights_file() runs checks 1-9
// of weights_format.md "What a reader checks" (the container, every value finite and bounded,
// the config's syntax) and returns the config and the tensors repacked into one float buffer. It
// knows nothing of the network: which tensors a DSLO network needs (check 10), and the config's
// validity rule and limits (check 11), are checked by network::check_network_file().
#include <cstddef>
#include <cstdint>
#include <istream>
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
/// Largest |value| of a weight or bias (check 8): trained, BatchNorm-folded weights are of order
/// 1 (the fold scales by at most 1/sqrt(eps) ~ 316); far larger values are a broken file.
constexpr float kMaxAbsWeight = 1e6f;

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
  [[nodiscard]] const float* get(const std::string& name,
                                 std::initializer_list<std::int64_t> shape) const;
};

/// Reads and validates `path`. Throws dslo::Error naming the file and the first problem found.
WeightsFile read_weights_file(const std::string& path);
/// The same from an open stream (the fuzz target's entry); `name` stands for the path.
WeightsFile read_weights(std::istream& in, const std::string& name);

/// Parses the `dslo_config` JSON text (exact keys, exact types, values in range).
/// Throws dslo::Error("config: ...").
ModelConfig parse_config(const std::string& json_text);

/// Throws dslo::Error(path + ": " + what): the one form of a weights-file error.
[[noreturn]] void fail(const std::string& path, const std::string& what);

/// "[a, b]" for a tensor shape, as the error messages print it.
std::string shape_string(const std::vector<std::int64_t>& shape);

}  // namespace dslo::weights
