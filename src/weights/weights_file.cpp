#include "weights/weights_file.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <set>

#include <nlohmann/json.hpp>

#include "dslo/error.hpp"
#include "weights/crc32.hpp"
#include "weights/safetensors.hpp"

namespace dslo::weights {
namespace {

using nlohmann::json;

// --- dslo_config: exact keys, exact types (weights_format.md "dslo_config")
// -----------------------

[[noreturn]] void bad_config(const std::string& what) { throw Error("config: " + what); }

void require_keys(const json& object, const std::string& where,
                  std::initializer_list<const char*> keys) {
  if (!object.is_object()) bad_config(where + " is not an object");
  std::set<std::string> wanted(keys.begin(), keys.end());
  for (const char* key : keys)
    if (!object.contains(key)) bad_config("missing key '" + where + key + "'");
  for (auto it = object.begin(); it != object.end(); ++it)
    if (!wanted.count(it.key())) bad_config("unexpected key '" + where + it.key() + "'");
}

int get_int(const json& object, const std::string& where, const char* key) {
  const json& v = object[key];
  if (!v.is_number_integer()) bad_config("'" + where + key + "' must be a JSON integer");
  const auto value = v.get<std::int64_t>();
  if (value < 0 || value > (1 << 30))
    bad_config("'" + where + key + "' = " + std::to_string(value) + " is out of range");
  return static_cast<int>(value);
}

float get_float(const json& object, const std::string& where, const char* key) {
  const json& v = object[key];
  if (!v.is_number()) bad_config("'" + where + key + "' must be a number");
  const double value = v.get<double>();
  if (!std::isfinite(value)) bad_config("'" + where + key + "' is not finite");
  return static_cast<float>(value);  // nearest float32 (weights_format.md)
}

// " (row r, column c)" of flat element i of a 2-D tensor, "" otherwise.
std::string element_position(const std::vector<std::int64_t>& shape, std::size_t i) {
  if (shape.size() != 2 || shape[1] <= 0) return "";
  const auto cols = static_cast<std::size_t>(shape[1]);
  return " (row " + std::to_string(i / cols) + ", column " + std::to_string(i % cols) + ")";
}

}  // namespace

void fail(const std::string& path, const std::string& what) { throw Error(path + ": " + what); }

std::string shape_string(const std::vector<std::int64_t>& shape) {
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

ModelConfig parse_config(const std::string& json_text) {
  json root;
  try {
    root = json::parse(json_text);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for a number like 1e999
    bad_config(std::string("dslo_config is not valid JSON: ") + e.what());
  }
  require_keys(root, "",
               {"num_points", "sample_seed", "preprocess", "levels", "coarse_cv", "refine_cv",
                "coarse_sa_k", "upconv_k", "relay_k"});
  ModelConfig c;
  c.num_points = get_int(root, "", "num_points");
  const json& seed = root["sample_seed"];
  if (!seed.is_number_integer() || seed.get<std::int64_t>() < 0 ||
      seed.get<std::int64_t>() >= (std::int64_t{1} << 32))
    bad_config("'sample_seed' must be a JSON integer in [0, 2^32)");
  c.sample_seed = seed.get<std::uint64_t>();

  const json& pre = root["preprocess"];
  require_keys(pre, "preprocess.", {"ground_y_max", "crop_abs_x", "crop_abs_z"});
  c.ground_y_max = get_float(pre, "preprocess.", "ground_y_max");
  c.crop_abs_x = get_float(pre, "preprocess.", "crop_abs_x");
  c.crop_abs_z = get_float(pre, "preprocess.", "crop_abs_z");

  const json& levels = root["levels"];
  if (!levels.is_array() || levels.size() != 4)
    bad_config("'levels' must be an array of exactly 4 objects");
  for (std::size_t l = 0; l < 4; ++l) {
    const std::string where = "levels[" + std::to_string(l) + "].";
    const json& level = levels[l];
    require_keys(level, where, {"points", "k", "grouping", "radius"});
    c.levels[l].points = get_int(level, where, "points");
    c.levels[l].k = get_int(level, where, "k");
    const json& grouping = level["grouping"];
    if (grouping == "knn")
      c.levels[l].grouping = Grouping::kKnn;
    else if (grouping == "ball")
      c.levels[l].grouping = Grouping::kBall;
    else
      bad_config("'" + where + "grouping' must be \"knn\" or \"ball\"");
    c.levels[l].radius = get_float(level, where, "radius");
  }
  for (const char* key : {"coarse_cv", "refine_cv"}) {
    const std::string where = std::string(key) + ".";
    const json& cv = root[key];
    require_keys(cv, where, {"k_query", "k_self"});
    const int kq = get_int(cv, where, "k_query"), ks = get_int(cv, where, "k_self");
    if (where == "coarse_cv.") {
      c.coarse_k_query = kq;
      c.coarse_k_self = ks;
    } else {
      c.refine_k_query = kq;
      c.refine_k_self = ks;
    }
  }
  c.coarse_sa_k = get_int(root, "", "coarse_sa_k");
  c.upconv_k = get_int(root, "", "upconv_k");
  c.relay_k = get_int(root, "", "relay_k");
  return c;
}

const float* WeightsFile::get(const std::string& name,
                              std::initializer_list<std::int64_t> shape) const {
  const auto it = tensors.find(name);
  if (it == tensors.end()) fail(path, "missing tensor '" + name + "'");
  const std::vector<std::int64_t> want(shape);
  if (it->second.shape != want)
    fail(path, "tensor '" + name + "' has shape " + shape_string(it->second.shape) + ", expected " +
                   shape_string(want));
  return values.data() + it->second.offset;
}

namespace {

// The checks after the container's structure (weights_format.md 2-9), on a file read by read_raw.
WeightsFile from_raw(const RawSafetensors& raw) {
  const std::string& path = raw.path;
  // Check 2: the data section is 64-byte aligned.
  if ((8 + raw.header_len) % kDataAlignment != 0)
    fail(path, "data section starts at byte " + std::to_string(8 + raw.header_len) +
                   ", not a multiple of " + std::to_string(kDataAlignment));
  const std::map<std::string, std::string> meta = read_metadata(raw, /*required=*/true);
  auto meta_value = [&](const char* key) -> const std::string& {
    const auto it = meta.find(key);
    if (it == meta.end()) fail(path, std::string("metadata key '") + key + "' is missing");
    return it->second;
  };

  // Check 4: format name and version.
  if (meta_value("format") != "dslo")
    fail(path, "metadata 'format' is '" + meta_value("format") +
                   "', expected 'dslo' (not a DSLO weights file)");
  const std::string& version_text = meta_value("dslo_format_version");
  if (version_text.empty() || version_text.size() > 9 ||
      version_text.find_first_not_of("0123456789") != std::string::npos)
    fail(path, "metadata 'dslo_format_version' = '" + version_text + "' is not a decimal integer");
  const int version = std::stoi(version_text);
  if (version > kFormatVersion)
    fail(path, "format version " + std::to_string(version) + " is newer than this library's " +
                   std::to_string(kFormatVersion));
  if (version < 1) fail(path, "format version " + std::to_string(version) + " is invalid");

  // Check 5: CRC-32 of the data section.
  const std::string& checksum_text = meta_value("dslo_checksum");
  if (checksum_text.size() != 8 ||
      checksum_text.find_first_not_of("0123456789abcdef") != std::string::npos)
    fail(path, "metadata 'dslo_checksum' = '" + checksum_text + "' is not 8 lowercase hex digits");
  const auto stored_crc = static_cast<std::uint32_t>(std::stoul(checksum_text, nullptr, 16));
  const std::uint32_t actual_crc = crc32(raw.data.data(), raw.data.size());
  if (actual_crc != stored_crc) {
    // A short file fails the checksum too; say "truncated" when that is the reason.
    std::size_t furthest_end = 0;
    for (auto it = raw.header.begin(); it != raw.header.end(); ++it) {
      const json& entry = it.value();
      if (it.key() != "__metadata__" && entry.is_object() && entry.contains("data_offsets") &&
          entry["data_offsets"].is_array() && entry["data_offsets"].size() == 2 &&
          entry["data_offsets"][1].is_number_unsigned())
        furthest_end = std::max(furthest_end, entry["data_offsets"][1].get<std::size_t>());
    }
    if (furthest_end > raw.data.size())
      fail(path, "truncated: the header's tensors need " + std::to_string(furthest_end) +
                     " data bytes, the file has " + std::to_string(raw.data.size()));
    char actual_hex[9];
    std::snprintf(actual_hex, sizeof actual_hex, "%08x", actual_crc);
    fail(path, "checksum mismatch: data section CRC-32 is " + std::string(actual_hex) +
                   ", metadata says " + checksum_text);
  }

  // Checks 6 and 7: every entry well formed, byte ranges tiling the data section.
  const std::vector<TensorRecord> records = index_tensors(raw, "F32");

  // Check 8: every value finite and within kMaxAbsWeight, the first offender in file order named.
  for (const TensorRecord& r : records) {
    const std::size_t count = (r.end - r.begin) / 4;
    for (std::size_t i = 0; i < count; ++i) {
      float v;
      std::memcpy(&v, raw.data.data() + r.begin + 4 * i, sizeof v);
      if (std::isfinite(v) && std::fabs(v) <= kMaxAbsWeight) continue;
      char text[64];
      std::snprintf(text, sizeof text, "%.9g", static_cast<double>(v));
      fail(path, "tensor '" + r.name + "' " + shape_string(r.shape) + ": element " +
                     std::to_string(i) + element_position(r.shape, i) + " = " + text +
                     (std::isfinite(v) ? " exceeds the limit |value| <= 1e6" : " is not finite"));
    }
  }

  // Check 9, the config's syntax (keys and types). Checks 10 (the tensor set of the layer graph)
  // and 11 (the config's validity rule and limits) belong to the network:
  // network::check_network_file().
  WeightsFile file;
  file.path = path;
  try {
    file.config = parse_config(meta_value("dslo_config"));
  } catch (const Error& e) {
    fail(path, e.problem());
  }
  if (const auto it = meta.find("dslo_description"); it != meta.end())
    file.description = it->second;

  // Repack into one float buffer (little-endian float32 on a little-endian host: a plain copy).
  static_assert(sizeof(float) == 4, "float32 expected");
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
                "the loader copies little-endian float32 as is");
  std::size_t total = 0;
  for (const TensorRecord& r : records) total += (r.end - r.begin) / 4;
  file.values.resize(total);
  std::size_t offset = 0;
  for (const TensorRecord& r : records) {
    std::memcpy(file.values.data() + offset, raw.data.data() + r.begin, r.end - r.begin);
    file.tensors[r.name] = TensorSlice{offset, r.shape};
    offset += (r.end - r.begin) / 4;
  }
  return file;
}

}  // namespace

WeightsFile read_weights_file(const std::string& path) {
  // Checks 1 and 3 (container): size, header length, JSON object without duplicate keys.
  return from_raw(read_raw(path, kMaxHeaderBytes));
}

WeightsFile read_weights(std::istream& in, const std::string& name) {
  return from_raw(read_raw(in, name, kMaxHeaderBytes));
}

}  // namespace dslo::weights
