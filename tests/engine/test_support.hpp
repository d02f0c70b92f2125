#pragma once
// Helpers of the engine tests: reading golden safetensors files (F32 and I32 tensors), writing
// weights files with chosen defects, and the location of the golden data.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "weights/crc32.hpp"
#include "weights/safetensors.hpp"

namespace dslo::test {

struct Tensor {
  std::string dtype;
  std::vector<std::int64_t> shape;
  std::vector<float> f32;         ///< when dtype == "F32"
  std::vector<std::int32_t> i32;  ///< when dtype == "I32"
  [[nodiscard]] std::size_t size() const { return dtype == "F32" ? f32.size() : i32.size(); }
};

/// Every tensor of a safetensors file, by name.
inline std::map<std::string, Tensor> read_tensors(
    const std::string& path, std::map<std::string, std::string>* meta = nullptr) {
  const weights::RawSafetensors raw = weights::read_raw(path, 100000000);
  if (meta != nullptr) *meta = weights::read_metadata(raw, false);
  std::map<std::string, Tensor> out;
  for (const weights::TensorRecord& r : weights::index_tensors(raw, "")) {
    Tensor t;
    t.dtype = r.dtype;
    t.shape = r.shape;
    const std::size_t count = (r.end - r.begin) / 4;
    if (r.dtype == "F32") {
      t.f32.resize(count);
      std::memcpy(t.f32.data(), raw.data.data() + r.begin, 4 * count);
    } else if (r.dtype == "I32") {
      t.i32.resize(count);
      std::memcpy(t.i32.data(), raw.data.data() + r.begin, 4 * count);
    }
    out[r.name] = std::move(t);
  }
  return out;
}

/// The directory of the reference's golden vectors: $DSLO_GOLDEN_DIR, else tests/data.
inline std::string golden_dir() {
  if (const char* env = std::getenv("DSLO_GOLDEN_DIR")) return env;
  return DSLO_TEST_DATA_DIR;
}

inline bool file_exists(const std::string& path) { return std::ifstream(path).good(); }

/// A weights file under construction: tensors in name order and metadata, written with the
/// layout of weights_format.md (64-byte aligned data, CRC-32 in the metadata) unless a test
/// asks for a defect.
struct WeightsWriter {
  std::map<std::string, std::string> metadata;
  std::map<std::string, Tensor> tensors;  // F32 only
  bool recompute_checksum = true;

  [[nodiscard]] std::vector<unsigned char> data_section() const {
    std::vector<unsigned char> data;
    for (const auto& [name, t] : tensors) {
      const auto* bytes = reinterpret_cast<const unsigned char*>(t.f32.data());
      data.insert(data.end(), bytes, bytes + 4 * t.f32.size());
    }
    return data;
  }

  /// The header JSON text (without padding), offsets following the tensors in name order.
  [[nodiscard]] std::string header(const std::vector<unsigned char>& data) const {
    nlohmann::ordered_json h;
    auto meta = metadata;
    if (recompute_checksum) {
      char hex[9];
      std::snprintf(hex, sizeof hex, "%08x", weights::crc32(data.data(), data.size()));
      meta["dslo_checksum"] = hex;
    }
    h["__metadata__"] = meta;
    std::size_t offset = 0;
    for (const auto& [name, t] : tensors) {
      h[name] = {{"dtype", t.dtype},
                 {"shape", t.shape},
                 {"data_offsets", {offset, offset + 4 * t.f32.size()}}};
      offset += 4 * t.f32.size();
    }
    return h.dump();
  }

  /// Whole file bytes from a header text and data (pads the header to 64-byte alignment).
  static std::vector<unsigned char> assemble(std::string header_text,
                                             const std::vector<unsigned char>& data) {
    while ((8 + header_text.size()) % 64 != 0) header_text.push_back(' ');
    std::vector<unsigned char> file;
    file.reserve(8 + header_text.size() + data.size());
    const std::uint64_t n = header_text.size();
    for (int i = 0; i < 8; ++i)
      file.push_back(static_cast<unsigned char>(n >> (8 * i)));  // little-endian N
    for (const char c : header_text) file.push_back(static_cast<unsigned char>(c));
    file.insert(file.end(), data.begin(), data.end());
    return file;
  }

  [[nodiscard]] std::vector<unsigned char> bytes() const {
    const auto data = data_section();
    return assemble(header(data), data);
  }
};

inline void write_file(const std::string& path, const std::vector<unsigned char>& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
}

}  // namespace dslo::test
