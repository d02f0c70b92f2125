// libFuzzer target: the weights loader (weights_format.md "What a reader checks") on arbitrary
// bytes. It must either refuse the input with a dslo::Error or return a model that keeps the
// loader's promises: every value finite and within the limit, the config within its limits, every
// tensor of the layer graph bound. Anything else (a crash, a sanitizer report, another exception,
// a broken promise) is a finding.
//
// The CRC-32 of weights_format.md check 5 would stop almost every mutation at check 5, so the
// target first writes the data section's true CRC over the 8 hex digits after the first
// "dslo_checksum":" of the header (same length, so nothing else moves). A mutated key or value
// is not repaired, so check 5 itself is still exercised.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <streambuf>
#include <string>

#include "dslo/error.hpp"
#include "model/model_impl.hpp"
#include "network/layer_graph.hpp"
#include "weights/crc32.hpp"
#include "weights/weights_file.hpp"

namespace {

// Reads the fuzzer's bytes in place.
class ByteView : public std::streambuf {
 public:
  ByteView(char* data, std::size_t size) { setg(data, data, data + size); }
};

void repair_checksum(std::string& bytes) {
  if (bytes.size() < 8) return;
  std::uint64_t n = 0;
  for (int i = 7; i >= 0; --i)
    n = (n << 8) | static_cast<unsigned char>(bytes[static_cast<std::size_t>(i)]);
  if (n > bytes.size() - 8) return;
  const std::string key = "\"dslo_checksum\":\"";
  const std::size_t at = bytes.find(key, 8);
  if (at == std::string::npos || at + key.size() + 8 > 8 + n) return;
  const std::size_t data = 8 + static_cast<std::size_t>(n);
  char hex[9];
  std::snprintf(hex, sizeof hex, "%08x",
                dslo::weights::crc32(bytes.data() + data, bytes.size() - data));
  std::memcpy(&bytes[at + key.size()], hex, 8);
}

[[noreturn]] void finding(const char* what) {
  std::fprintf(stderr, "fuzz_weights: %s\n", what);
  std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  repair_checksum(bytes);
  ByteView view(bytes.data(), bytes.size());
  std::istream in(&view);
  try {
    const dslo::ModelImpl model(dslo::weights::read_weights(in, "fuzz-input"));
    for (const float v : model.file().values)
      if (!(std::isfinite(v) && std::fabs(v) <= dslo::weights::kMaxAbsWeight))
        finding("a loaded value is not finite or beyond the limit");
    try {
      dslo::network::validate_config(model.config());
    } catch (const dslo::Error&) {
      finding("a loaded config breaks its rule or limits");
    }
    if (model.weights().head[0].translation.weight == nullptr) finding("a layer is not bound");
  } catch (const dslo::Error&) {
    // refused, with a message: what the loader must do with a bad file
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz_weights: unexpected exception: %s\n", e.what());
    std::abort();
  }
  return 0;
}
