#pragma once
// Structural reader of a safetensors file: 8-byte little-endian header length N, an N-byte JSON
// header mapping each tensor name to {dtype, shape, data_offsets}, an optional "__metadata__" map
// of strings, then the data section. The pieces are separate functions so that the weights-file
// reader (weights_file.hpp) can run the checks of weights_format.md in the order it lists them.
// Every function throws dslo::Error naming the file and the problem.
#include <cstddef>
#include <cstdint>
#include <istream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace dslo::weights {

struct TensorRecord {
  std::string name;
  std::string dtype;                ///< safetensors dtype string ("F32", ...)
  std::vector<std::int64_t> shape;  ///< PyTorch order
  std::size_t begin = 0, end = 0;   ///< byte range [begin, end) inside the data section
};

struct RawSafetensors {
  std::string path;
  std::uint64_t header_len = 0;     ///< N [bytes]
  nlohmann::json header;            ///< the parsed header object (metadata included)
  std::vector<unsigned char> data;  ///< the whole data section, file bytes 8 + N to the end
};

/// Largest data section read_raw() accepts by default [bytes] (weights_format.md check 1).
constexpr std::uint64_t kMaxDataBytes = std::uint64_t{256} << 20;

/// Reads `path` front to back: size >= 8, N <= max_header_len, N <= size - 8, the header parses
/// as a JSON object without duplicate top-level keys, the data section (the rest) is at most
/// max_data_bytes. Every read is checked, and the file is streamed to its end rather than sized
/// by seeking, so a FIFO or a /proc file is read like a regular file; a directory is refused.
RawSafetensors read_raw(const std::string& path, std::uint64_t max_header_len,
                        std::uint64_t max_data_bytes = kMaxDataBytes);
/// The same from an open stream; `path` names it in the messages.
RawSafetensors read_raw(std::istream& in, const std::string& path, std::uint64_t max_header_len,
                        std::uint64_t max_data_bytes = kMaxDataBytes);

/// "__metadata__": must exist (when `required`), be an object, and hold only string values.
std::map<std::string, std::string> read_metadata(const RawSafetensors& raw, bool required);

/// Every tensor entry checked (dtype == required_dtype, non-negative integer shape, offsets a pair
/// begin <= end sized for dtype and shape), then the ranges sorted by begin must tile the data
/// section exactly: start at 0, no hole, no overlap, the last one ending at the end of the file.
std::vector<TensorRecord> index_tensors(const RawSafetensors& raw,
                                        const std::string& required_dtype);

/// Bytes per element of a safetensors dtype, 0 if unknown.
std::size_t dtype_size(const std::string& dtype) noexcept;

}  // namespace dslo::weights
