#include "weights/safetensors.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <istream>
#include <limits>
#include <set>

#include "dslo/error.hpp"

namespace dslo::weights {
namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(path + ": " + what);
}

// Parses the header, rejecting duplicate top-level keys (nlohmann would silently keep the last).
json parse_header(const std::string& path, const std::string& text) {
  std::set<std::string> seen;
  std::string duplicate;
  json::parser_callback_t on_event = [&](int depth, json::parse_event_t event, json& parsed) {
    if (event == json::parse_event_t::key && depth == 1 && duplicate.empty()) {
      const std::string key = parsed.get<std::string>();
      if (!seen.insert(key).second) duplicate = key;
    }
    return true;
  };
  json header;
  try {
    header = json::parse(text, on_event);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for a number like 1e999
    fail(path, std::string("bad JSON header: ") + e.what());
  }
  if (!duplicate.empty()) fail(path, "duplicate key '" + duplicate + "' in the header");
  if (!header.is_object()) fail(path, "bad JSON header: not an object");
  return header;
}

TensorRecord parse_record(const std::string& path, const std::string& name, const json& entry,
                          const std::string& required_dtype) {
  auto bad = [&](const std::string& what) { fail(path, "tensor '" + name + "': " + what); };
  if (!entry.is_object()) bad("header entry is not an object");
  for (const char* key : {"dtype", "shape", "data_offsets"})
    if (!entry.contains(key)) bad(std::string("missing '") + key + "'");
  TensorRecord r;
  r.name = name;
  if (!entry["dtype"].is_string()) bad("dtype is not a string");
  r.dtype = entry["dtype"].get<std::string>();
  if (!required_dtype.empty() && r.dtype != required_dtype)
    bad("dtype " + r.dtype + ", expected " + required_dtype);
  const std::size_t elem = dtype_size(r.dtype);
  if (elem == 0) bad("unknown dtype '" + r.dtype + "'");

  const json& shape = entry["shape"];
  if (!shape.is_array()) bad("shape is not an array");
  std::uint64_t count = 1;
  for (const json& d : shape) {
    if (!d.is_number_integer() || d.get<std::int64_t>() < 0)
      bad("shape has a non-integer or negative dimension");
    const auto dim = d.get<std::uint64_t>();
    if (dim != 0 && count > std::numeric_limits<std::uint64_t>::max() / dim / elem)
      bad("shape overflows");
    count *= dim;
    r.shape.push_back(static_cast<std::int64_t>(dim));
  }

  const json& offsets = entry["data_offsets"];
  if (!offsets.is_array() || offsets.size() != 2 || !offsets[0].is_number_unsigned() ||
      !offsets[1].is_number_unsigned())
    bad("data_offsets is not a pair of non-negative integers");
  const auto begin = offsets[0].get<std::uint64_t>(), end = offsets[1].get<std::uint64_t>();
  if (end < begin) bad("data_offsets end before begin");
  if (end - begin != count * elem)
    bad("byte range [" + std::to_string(begin) + ", " + std::to_string(end) + ") holds " +
        std::to_string(end - begin) + " bytes but dtype and shape need " +
        std::to_string(count * elem));
  r.begin = static_cast<std::size_t>(begin);
  r.end = static_cast<std::size_t>(end);
  return r;
}

}  // namespace

std::size_t dtype_size(const std::string& dtype) noexcept {
  if (dtype == "F64" || dtype == "I64" || dtype == "U64") return 8;
  if (dtype == "F32" || dtype == "I32" || dtype == "U32") return 4;
  if (dtype == "F16" || dtype == "BF16" || dtype == "I16" || dtype == "U16") return 2;
  if (dtype == "I8" || dtype == "U8" || dtype == "BOOL" || dtype == "F8_E4M3" || dtype == "F8_E5M2")
    return 1;
  return 0;
}

RawSafetensors read_raw(std::istream& in, const std::string& path, std::uint64_t max_header_len,
                        std::uint64_t max_data_bytes) {
  // Read front to back, each step checked: the same messages for a regular file, a FIFO or a
  // /proc file, and nothing read past what a step needs (no size from seeking, which a stream
  // does not have).
  auto read_up_to = [&](char* out, std::uint64_t count) -> std::uint64_t {
    in.read(out, static_cast<std::streamsize>(count));
    if (in.bad()) fail(path, "read error");
    return static_cast<std::uint64_t>(in.gcount());
  };
  unsigned char len_bytes[8];
  const std::uint64_t got = read_up_to(reinterpret_cast<char*>(len_bytes), 8);
  if (got < 8)
    fail(path,
         "truncated: " + std::to_string(got) + " bytes, too short for the 8-byte header length");
  std::uint64_t header_len = 0;  // little-endian, whatever the host order
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | len_bytes[i];
  if (header_len > max_header_len)
    fail(path, "header length " + std::to_string(header_len) + " exceeds the limit of " +
                   std::to_string(max_header_len) + " bytes");

  RawSafetensors raw;
  raw.path = path;
  raw.header_len = header_len;
  std::string header_text(static_cast<std::size_t>(header_len), '\0');
  const std::uint64_t header_got = read_up_to(header_text.data(), header_len);
  if (header_got < header_len)
    fail(path, "truncated: header length " + std::to_string(header_len) + " exceeds the " +
                   std::to_string(header_got) + " bytes after it");
  raw.header = parse_header(path, header_text);

  // The data section, to the end of the stream, in chunks (its size is not known in advance).
  constexpr std::size_t kChunk = std::size_t{1} << 20;
  for (;;) {
    const std::size_t size = raw.data.size();
    if (size > max_data_bytes)
      fail(path, "data section exceeds the limit of " + std::to_string(max_data_bytes) + " bytes");
    raw.data.resize(size + kChunk);
    const std::uint64_t n = read_up_to(reinterpret_cast<char*>(raw.data.data() + size), kChunk);
    raw.data.resize(size + static_cast<std::size_t>(n));
    if (n < kChunk) break;  // end of the stream (a read error has thrown)
  }
  if (raw.data.size() > max_data_bytes)
    fail(path, "data section exceeds the limit of " + std::to_string(max_data_bytes) + " bytes");
  raw.data.shrink_to_fit();
  return raw;
}

RawSafetensors read_raw(const std::string& path, std::uint64_t max_header_len,
                        std::uint64_t max_data_bytes) {
  std::error_code ec;
  const std::filesystem::file_status status = std::filesystem::status(path, ec);
  if (std::filesystem::is_directory(status)) fail(path, "is a directory, not a weights file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open the file");
  return read_raw(in, path, max_header_len, max_data_bytes);
}

std::map<std::string, std::string> read_metadata(const RawSafetensors& raw, bool required) {
  std::map<std::string, std::string> metadata;
  const auto it = raw.header.find("__metadata__");
  if (it == raw.header.end()) {
    if (required) fail(raw.path, "no __metadata__ in the header");
    return metadata;
  }
  if (!it->is_object()) fail(raw.path, "__metadata__ is not an object");
  for (auto m = it->begin(); m != it->end(); ++m) {
    if (!m.value().is_string())
      fail(raw.path, "__metadata__ value '" + m.key() + "' is not a string");
    metadata[m.key()] = m.value().get<std::string>();
  }
  return metadata;
}

std::vector<TensorRecord> index_tensors(const RawSafetensors& raw,
                                        const std::string& required_dtype) {
  std::vector<TensorRecord> tensors;
  for (auto it = raw.header.begin(); it != raw.header.end(); ++it)
    if (it.key() != "__metadata__")
      tensors.push_back(parse_record(raw.path, it.key(), it.value(), required_dtype));

  std::sort(tensors.begin(), tensors.end(), [](const TensorRecord& a, const TensorRecord& b) {
    return a.begin < b.begin || (a.begin == b.begin && a.end < b.end);
  });
  const std::size_t data_size = raw.data.size();
  std::size_t expected_begin = 0;
  for (const TensorRecord& r : tensors) {
    if (r.end > data_size)
      fail(raw.path, "truncated: tensor '" + r.name + "' ends at data byte " +
                         std::to_string(r.end) + " but the data section has " +
                         std::to_string(data_size) + " bytes");
    if (r.begin > expected_begin)
      fail(raw.path, "hole in the data section before tensor '" + r.name + "' (bytes " +
                         std::to_string(expected_begin) + " to " + std::to_string(r.begin) + ")");
    if (r.begin < expected_begin)
      fail(raw.path, "tensor '" + r.name + "' overlaps the tensor before it (starts at data byte " +
                         std::to_string(r.begin) + ", previous ends at " +
                         std::to_string(expected_begin) + ")");
    expected_begin = r.end;
  }
  if (expected_begin != data_size)
    fail(raw.path, "data section has " + std::to_string(data_size - expected_begin) +
                       " trailing bytes after the last tensor");
  return tensors;
}

}  // namespace dslo::weights
