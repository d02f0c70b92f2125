// Weights loader (weights_format.md "What a reader checks"): a valid file loads; every defect
// gives a dslo::Error naming the file and the first problem.
#include <catch2/catch.hpp>

#include <sys/stat.h>

#include <cstdio>
#include <functional>
#include <limits>
#include <thread>

#include "dslo/error.hpp"
#include "dslo/model.hpp"
#include "network/layer_graph.hpp"
#include "test_support.hpp"
#include "weights/crc32.hpp"
#include "weights/weights_file.hpp"

using dslo::test::WeightsWriter;

namespace {

const std::string kScratch = DSLO_TEST_SCRATCH_DIR;

// A valid writer holding the reference's small golden weights (every canonical tensor).
WeightsWriter valid_writer() {
  const std::string source = dslo::test::golden_dir() + "/golden_small_weights.safetensors";
  REQUIRE(dslo::test::file_exists(source));
  WeightsWriter w;
  w.tensors = dslo::test::read_tensors(source, &w.metadata);
  return w;
}

// Writes `bytes` to a scratch file and returns the loader's error message ("" when it loads).
std::string load_error(const std::vector<unsigned char>& bytes, const std::string& name) {
  const std::string path = kScratch + "/" + name + ".safetensors";
  dslo::test::write_file(path, bytes);
  try {
    (void)dslo::Model::load(path);
  } catch (const dslo::Error& e) {
    const std::string what = e.what();
    CHECK(what.find(path) != std::string::npos);  // every message names the file
    return what;
  }
  return "";
}

}  // namespace

TEST_CASE("crc32 matches zlib's check value", "[weights]") {
  CHECK(dslo::weights::crc32("123456789", 9) == 0xcbf43926u);
  CHECK(dslo::weights::crc32("", 0) == 0u);
}

TEST_CASE("a valid weights file loads, with its config and description", "[weights]") {
  const WeightsWriter w = valid_writer();
  CHECK(load_error(w.bytes(), "valid").empty());
  const auto model = dslo::Model::load(kScratch + "/valid.safetensors");
  CHECK(model->config().num_points == 1024);  // the small config
  CHECK(model->config().levels[3].points == 32);
  CHECK(model->description().find("untrained") != std::string::npos);
  // The engine's list of layers is exactly the file's set of tensors.
  CHECK(dslo::network::layer_specs(model->config()).size() * 2 == w.tensors.size());
}

TEST_CASE("loader failures name the file and the first problem", "[weights]") {
  const WeightsWriter valid = valid_writer();

  SECTION("missing file") {
    CHECK_THROWS_WITH(dslo::Model::load(kScratch + "/does_not_exist.safetensors"),
                      Catch::Contains("cannot open"));
  }
  SECTION("truncated file") {
    auto bytes = valid.bytes();
    bytes.resize(bytes.size() - 100);
    CHECK_THAT(load_error(bytes, "truncated"), Catch::Contains("truncated"));
    bytes.resize(5);
    CHECK_THAT(load_error(bytes, "truncated_tiny"), Catch::Contains("truncated"));
  }
  SECTION("corrupt data byte -> checksum") {
    auto bytes = valid.bytes();
    bytes[bytes.size() - 7] ^= 0x40;
    CHECK_THAT(load_error(bytes, "corrupt"), Catch::Contains("checksum mismatch"));
  }
  SECTION("newer format version names both numbers") {
    WeightsWriter w = valid;
    w.metadata["dslo_format_version"] = "2";
    CHECK_THAT(load_error(w.bytes(), "version"),
               Catch::Contains("format version 2 is newer than this library's 1"));
    w.metadata["dslo_format_version"] = "0";
    CHECK_THAT(load_error(w.bytes(), "version0"), Catch::Contains("format version 0 is invalid"));
    w.metadata["dslo_format_version"] = "one";
    CHECK_THAT(load_error(w.bytes(), "version_text"), Catch::Contains("not a decimal integer"));
  }
  SECTION("not a DSLO file") {
    WeightsWriter w = valid;
    w.metadata["format"] = "gguf";
    CHECK_THAT(load_error(w.bytes(), "format"), Catch::Contains("expected 'dslo'"));
    w.metadata.erase("format");
    CHECK_THAT(load_error(w.bytes(), "format_missing"), Catch::Contains("'format' is missing"));
  }
  SECTION("missing tensor") {
    WeightsWriter w = valid;
    w.tensors.erase("lstm.forget.bias");
    CHECK_THAT(load_error(w.bytes(), "missing"),
               Catch::Contains("missing tensor 'lstm.forget.bias'"));
  }
  SECTION("unexpected extra tensor") {
    WeightsWriter w = valid;
    w.tensors["lstm.peephole.weight"] = w.tensors["lstm.forget.bias"];
    CHECK_THAT(load_error(w.bytes(), "extra"),
               Catch::Contains("unexpected tensor 'lstm.peephole.weight'"));
  }
  SECTION("wrong shape") {
    WeightsWriter w = valid;
    w.tensors["relay.cell.mlp.0.weight"].shape = {67, 64};
    CHECK_THAT(load_error(w.bytes(), "shape"),
               Catch::Contains("'relay.cell.mlp.0.weight' has shape [67, 64], expected [64, 67]"));
  }
  SECTION("wrong dtype") {
    WeightsWriter w = valid;
    w.tensors["head.l0.hidden.bias"].dtype = "I32";
    CHECK_THAT(load_error(w.bytes(), "dtype"), Catch::Contains("dtype I32, expected F32"));
  }
  SECTION("bad JSON header") {
    const auto data = valid.data_section();
    std::string header = valid.header(data);
    header[header.size() / 2] = '{';
    CHECK_THAT(load_error(WeightsWriter::assemble(header, data), "json"),
               Catch::Contains("bad JSON header"));
  }
  SECTION("duplicate tensor name") {
    const auto data = valid.data_section();
    const nlohmann::ordered_json h = nlohmann::ordered_json::parse(valid.header(data));
    // Repeat the first tensor's entry at the end: a parser that keeps one of the two would hide it.
    const auto first = std::next(h.begin());  // after __metadata__
    std::string header = h.dump();
    header.pop_back();
    header += ",\"" + first.key() + "\":" + first.value().dump() + "}";
    CHECK_THAT(load_error(WeightsWriter::assemble(header, data), "duplicate"),
               Catch::Contains("duplicate key"));
  }
  SECTION("misaligned data section") {
    const auto data = valid.data_section();
    std::string header = valid.header(data) + "  ";
    while ((8 + header.size()) % 64 != 1) header.push_back(' ');
    std::vector<unsigned char> file(8);
    for (int i = 0; i < 8; ++i)
      file[static_cast<std::size_t>(i)] = static_cast<unsigned char>(header.size() >> (8 * i));
    file.insert(file.end(), header.begin(), header.end());
    file.insert(file.end(), data.begin(), data.end());
    CHECK_THAT(load_error(file, "misaligned"), Catch::Contains("not a multiple of 64"));
  }
  SECTION("hole and overlap in the data section") {
    const auto data = valid.data_section();
    nlohmann::ordered_json h = nlohmann::ordered_json::parse(valid.header(data));
    auto shifted = h;
    for (auto it = shifted.begin(); it != shifted.end(); ++it)
      if (it.key() != "__metadata__") {
        auto& off = it.value()["data_offsets"];
        if (off[0].get<std::size_t>() > 0) {  // every tensor but the first moves 4 bytes later
          off[0] = off[0].get<std::size_t>() + 4;
          off[1] = off[1].get<std::size_t>() + 4;
        }
      }
    auto padded = data;
    padded.insert(padded.end(), 4, 0);
    // The checksum is over the data as written, so only the layout rule fails.
    char hex[9];
    std::snprintf(hex, sizeof hex, "%08x", dslo::weights::crc32(padded.data(), padded.size()));
    shifted["__metadata__"]["dslo_checksum"] = hex;
    CHECK_THAT(load_error(WeightsWriter::assemble(shifted.dump(), padded), "hole"),
               Catch::Contains("hole in the data section"));

    auto overlapping = h;
    for (auto it = overlapping.begin(); it != overlapping.end(); ++it)
      if (it.key() != "__metadata__" && it.value()["data_offsets"][0].get<std::size_t>() > 0) {
        auto& off = it.value()["data_offsets"];
        off[0] = off[0].get<std::size_t>() - 4;
        off[1] = off[1].get<std::size_t>() - 4;
        break;  // only the second tensor moves back onto the first
      }
    CHECK_THAT(load_error(WeightsWriter::assemble(overlapping.dump(), data), "overlap"),
               Catch::Contains("overlaps"));
  }
  SECTION("invalid config") {
    WeightsWriter w = valid;
    auto config = nlohmann::json::parse(w.metadata["dslo_config"]);
    config["levels"][0]["points"] = 4096;  // more than num_points (1024)
    w.metadata["dslo_config"] = config.dump();
    CHECK_THAT(load_error(w.bytes(), "config_points"),
               Catch::Contains("levels[0].points = 4096 exceeds"));
    config = nlohmann::json::parse(valid.metadata.at("dslo_config"));
    config["relay_k"] = 4.0;  // integers must be JSON integers
    w.metadata["dslo_config"] = config.dump();
    CHECK_THAT(load_error(w.bytes(), "config_float"),
               Catch::Contains("'relay_k' must be a JSON integer"));
    config = nlohmann::json::parse(valid.metadata.at("dslo_config"));
    config["extra"] = 1;
    w.metadata["dslo_config"] = config.dump();
    CHECK_THAT(load_error(w.bytes(), "config_extra"), Catch::Contains("unexpected key 'extra'"));
    config = nlohmann::json::parse(valid.metadata.at("dslo_config"));
    config.erase("upconv_k");
    w.metadata["dslo_config"] = config.dump();
    CHECK_THAT(load_error(w.bytes(), "config_missing"), Catch::Contains("missing key 'upconv_k'"));
  }
}

TEST_CASE("non-finite and absurd values are refused, naming the tensor and the element",
          "[weights]") {
  // Issue 10, defect 2: a file whose checksum matches but holds a NaN, an Inf or 1e38 loaded and
  // gave NaN poses reported as ok.
  const WeightsWriter valid = valid_writer();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  struct Case {
    const char* tensor;
    std::size_t index;
    float value;
    const char* message;
  };
  const Case cases[] = {
      {"pyramid.l1.mlp.0.weight", 21, nan,
       "tensor 'pyramid.l1.mlp.0.weight' [16, 19]: element 21 (row 1, column 2) = nan is not "
       "finite"},
      {"head.l0.rotation.bias", 2, -inf,
       "tensor 'head.l0.rotation.bias' [4]: element 2 = -inf is not finite"},
      {"cv.l2.embed.0.weight", 0, 1e38f, "element 0 (row 0, column 0) = 9.99999968e+37 exceeds"},
      {"lstm.forget.weight", 319, -2e6f, "element 319 (row 0, column 319) = -2000000 exceeds"}};
  for (const Case& c : cases) {
    INFO(c.tensor);
    WeightsWriter w = valid;
    w.tensors[c.tensor].f32[c.index] = c.value;
    CHECK_THAT(load_error(w.bytes(), "values"), Catch::Contains(c.message));
  }
  // The limit itself loads.
  WeightsWriter w = valid;
  w.tensors["head.l0.translation.bias"].f32[0] = -1e6f;
  CHECK(load_error(w.bytes(), "values_limit").empty());
}

TEST_CASE("a JSON number beyond double is a named error, not another exception", "[weights]") {
  // Found by fuzz_weights (fuzz/regressions/weights/json_number_overflow_in_header): nlohmann
  // reports "number overflow parsing '7e11424'" as out_of_range, not parse_error, and it escaped
  // Model::load as something other than a dslo::Error.
  const WeightsWriter valid = valid_writer();
  const auto data = valid.data_section();
  std::string header = valid.header(data);
  const std::string key = "\"data_offsets\":[0,";
  const std::size_t at = header.find(key);
  REQUIRE(at != std::string::npos);
  header.replace(at, key.size(), "\"data_offsets\":[7e11424,");
  std::string message;
  try {
    const std::string path = kScratch + "/number_overflow.safetensors";
    dslo::test::write_file(path, WeightsWriter::assemble(header, data));
    (void)dslo::Model::load(path);
  } catch (const dslo::Error& e) {
    message = e.what();
  }  // any other exception fails the test case
  CHECK_THAT(message, Catch::Contains("bad JSON header") && Catch::Contains("7e11424"));

  WeightsWriter w = valid;
  w.metadata["dslo_config"] = R"({"num_points": 1e999})";
  CHECK_THAT(load_error(w.bytes(), "config_overflow"),
             Catch::Contains("dslo_config is not valid JSON") && Catch::Contains("1e999"));
}

TEST_CASE("a config beyond the stated limits is refused by name", "[weights]") {
  // Issue 10, defect 3: num_points = 1e9 passed validation, then a stream grew past 8 GB.
  const WeightsWriter valid = valid_writer();
  auto with = [&](const std::function<void(nlohmann::json&)>& edit) {
    WeightsWriter w = valid;
    auto config = nlohmann::json::parse(w.metadata.at("dslo_config"));
    edit(config);
    w.metadata["dslo_config"] = config.dump();
    return load_error(w.bytes(), "config_limits");
  };
  CHECK_THAT(with([](auto& c) { c["num_points"] = 1000000000; }),
             Catch::Contains("num_points = 1000000000 must be in [1, 32768]"));
  CHECK_THAT(with([](auto& c) {
               c["num_points"] = 32768;
               c["levels"][0]["points"] = 16384;
             }),
             Catch::Contains("levels[0].points = 16384 exceeds the limit of 8192"));
  // A k above the kNN kernel's stack buffer (GridKnn::kMaxK = 256) used to pass the rule.
  CHECK_THAT(with([](auto& c) {
               c["num_points"] = 8192;
               c["levels"][0]["points"] = 4096;
               c["levels"][0]["k"] = 300;
             }),
             Catch::Contains("levels[0].k = 300 exceeds the limit of 64"));
  CHECK_THAT(with([](auto& c) { c["relay_k"] = 65; }),
             Catch::Contains("relay_k = 65 exceeds the limit of 64"));
  CHECK_THAT(with([](auto& c) {
               c["levels"][1]["grouping"] = "ball";
               c["levels"][1]["radius"] = 1e30;
             }),
             Catch::Contains("levels[1].radius = 1e+30 must be in [0, 100] m"));
  CHECK_THAT(with([](auto& c) { c["preprocess"]["crop_abs_x"] = 0.0; }),
             Catch::Contains("preprocess.crop_abs_x = 0 must be in (0, 1000] m"));
  CHECK_THAT(with([](auto& c) { c["preprocess"]["crop_abs_z"] = 1e30; }),
             Catch::Contains("preprocess.crop_abs_z = 1e+30 must be in (0, 1000] m"));
  CHECK_THAT(with([](auto& c) { c["preprocess"]["ground_y_max"] = -5000.0; }),
             Catch::Contains("preprocess.ground_y_max = -5000 must be in [-1000, 1000] m"));
  // At the limits (with the small config's levels) it loads.
  CHECK(with([](auto& c) {
          c["num_points"] = 32768;
          c["preprocess"]["crop_abs_x"] = 1000.0;
          c["relay_k"] = 32;
        }).empty());
}

TEST_CASE("non-regular files: a directory is refused, a FIFO and /proc are read as streams",
          "[weights]") {
  // Issue 10, defect 4: tellg() and the 8-byte read were unchecked, so a directory, a FIFO or a
  // /proc file gave a size of 2^64-1 and a header length that varied from build to build.
  auto error_of = [](const std::string& path) -> std::string {
    try {
      (void)dslo::Model::load(path);
    } catch (const dslo::Error& e) {
      return e.what();
    }
    return "";
  };
  CHECK_THAT(error_of(kScratch), Catch::Contains(kScratch + ": is a directory"));
  // /proc/self/status begins with "Name:\t" and the process name, read as a little-endian
  // length: far beyond the limit, and the same message every time.
  const std::string proc = error_of("/proc/self/status");
  CHECK_THAT(proc, Catch::Matches(".*/proc/self/status: header length [0-9]+ exceeds the limit of "
                                  "100000000 bytes"));
  CHECK(error_of("/proc/self/status") == proc);
  // /dev/zero: a zero header length, then an empty header; the endless data is never read.
  CHECK_THAT(error_of("/dev/zero"), Catch::Contains("/dev/zero: bad JSON header"));

  // A valid file through a FIFO loads.
  const std::string fifo = kScratch + "/weights.fifo";
  std::remove(fifo.c_str());
  REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
  const std::vector<unsigned char> bytes = valid_writer().bytes();
  std::thread writer([&] { dslo::test::write_file(fifo, bytes); });
  std::string error;
  try {
    const auto model = dslo::Model::load(fifo);
    CHECK(model->config().num_points == 1024);
  } catch (const dslo::Error& e) {
    error = e.what();
  }
  writer.join();
  CHECK(error.empty());
  std::remove(fifo.c_str());
}
