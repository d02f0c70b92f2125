// libFuzzer target: a stream of scans through dslo::Odometry. The input is a small program of
// frames (below) run on a tiny DSLO config (the small golden weights, 256 points), so a run
// takes milliseconds. Findings: a crash or sanitizer report, an exception from push(), a
// non-finite pose with any status, an ok pose that is not a rigid motion within the stream's
// plausibility bound, or identity not returned for invalid input.
//
// Input: byte 0 = options (bit 0 sequential_init off, 1 temporal off, 2 relay nearest, 3 no
// pyramid reuse, 4 lenient checks: min_points 1, min_extent 0, max_coordinate 3e38, so that
// degenerate and absurd points reach the network and the kernels). Then, until the input ends,
// one op byte each:
//   op % 4 == 0  raw frame: u16 count (at most 2048) and count * 12 bytes of float32 x, y, z
//   op % 4 == 1  synthetic frame u8 % 20 of the base sequence, every (1 + u8 % 8)-th point, then
//                u8 % 17 patches (u16 point, u8 axis, float32 value)
//   op % 4 == 2  reset()
//   op % 4 == 3  synthetic frame u8 % 20, unchanged
// and bits 2-4 of op pick the time step: 0.1 s (most), 0 s, -0.05 s, 1 ms, 5 s, or NaN.
#include <unistd.h>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "dslo/dslo.hpp"
#include "synth/synth.hpp"
#include "test_support.hpp"

namespace {

struct Fixture {
  std::shared_ptr<const dslo::Model> model;
  std::vector<std::vector<float>> base;  // 20 synthetic scans, 4 floats a point
  Eigen::Isometry3d Tr = dslo::tools::synthetic_T_cam_lidar();

  Fixture() {
    // The small golden weights with a tiny config (the tensors do not depend on it).
    dslo::test::WeightsWriter w;
    w.tensors = dslo::test::read_tensors(
        std::string(DSLO_TEST_DATA_DIR) + "/golden_small_weights.safetensors", &w.metadata);
    w.metadata["dslo_config"] =
        R"({"num_points":256,"sample_seed":0,"preprocess":{"ground_y_max":1.1,"crop_abs_x":30.0,)"
        R"("crop_abs_z":30.0},"levels":[{"points":128,"k":8,"grouping":"knn","radius":0.0},)"
        R"({"points":64,"k":8,"grouping":"knn","radius":0.0},{"points":32,"k":8,"grouping":)"
        R"("ball","radius":4.0},{"points":16,"k":8,"grouping":"knn","radius":0.0}],"coarse_cv":)"
        R"({"k_query":16,"k_self":4},"refine_cv":{"k_query":6,"k_self":4},"coarse_sa_k":8,)"
        R"("upconv_k":8,"relay_k":4})";
    char path[] = "/tmp/dslo_fuzz_stream_XXXXXX";
    const int fd = mkstemp(path);
    if (fd < 0) std::abort();
    close(fd);
    dslo::test::write_file(path, w.bytes());
    model = dslo::Model::load(path);
    std::remove(path);
    dslo::tools::SynthOptions options;
    options.frames = 20;
    options.columns = 256;
    const dslo::tools::SyntheticSequence sequence(options);
    base.resize(20);
    for (int t = 0; t < 20; ++t) sequence.scan(t, base[static_cast<std::size_t>(t)]);
  }
};

class Reader {
 public:
  Reader(const std::uint8_t* data, std::size_t size) : p_(data), end_(data + size) {}
  [[nodiscard]] bool done() const { return p_ >= end_; }
  std::uint8_t u8() { return done() ? 0 : *p_++; }
  std::uint16_t u16() { return static_cast<std::uint16_t>(u8() | (u8() << 8)); }
  float f32() {
    std::uint32_t bits = 0;
    for (int i = 0; i < 4; ++i) bits |= static_cast<std::uint32_t>(u8()) << (8 * i);
    float v;
    std::memcpy(&v, &bits, sizeof v);
    return v;
  }
  [[nodiscard]] std::size_t left() const { return static_cast<std::size_t>(end_ - p_); }

 private:
  const std::uint8_t* p_;
  const std::uint8_t* end_;
};

[[noreturn]] void finding(const char* what, const dslo::FrameResult& r) {
  std::fprintf(stderr, "fuzz_stream: %s (status %s)\n", what, dslo::to_string(r.status));
  std::abort();
}

void check(const dslo::FrameResult& r) {
  const Eigen::Matrix4d rel = r.T_prev_cur.matrix(), world = r.T_world_cur.matrix();
  if (!rel.allFinite() || !world.allFinite()) finding("a non-finite pose", r);
  if (r.status == dslo::FrameStatus::kInvalidInput &&
      (rel != Eigen::Matrix4d::Identity() || world != Eigen::Matrix4d::Identity()))
    finding("invalid input without identity poses", r);
  if (!r.ok()) return;
  const Eigen::Matrix3d R = rel.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-3)
    finding("an ok pose that is not a rotation", r);
  // The loosest bound any frame of this target can have: max_speed (100 m/s) over a 5 s step
  // times the largest gap max_rejections allows... bounded well below 1e5 m.
  if (rel.topRightCorner<3, 1>().norm() > 1e5) finding("an ok pose beyond any bound", r);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Fixture fixture;
  Reader in(data, size);
  const std::uint8_t flags = in.u8();
  dslo::OdometryOptions options;
  options.num_threads = 1;
  options.sequential_init = (flags & 1) == 0;
  options.temporal = (flags & 2) == 0;
  options.relay = (flags & 4) != 0 ? dslo::RelayMode::kNearest : dslo::RelayMode::kLearned;
  options.reuse_pyramid = (flags & 8) == 0;
  if ((flags & 16) != 0) {
    options.min_points = 1;
    options.min_extent = 0;
    options.max_coordinate = 3e38;
  }
  dslo::Odometry odometry(fixture.model, fixture.Tr, options);
  static const double kSteps[8] = {0.1,   0.1,  0.1, 0.0,
                                   -0.05, 1e-3, 5.0, std::numeric_limits<double>::quiet_NaN()};
  double time = 0;
  std::vector<float> scan;
  for (int frames = 0; !in.done() && frames < 64; ++frames) {
    const std::uint8_t op = in.u8();
    const double step = kSteps[(op >> 2) & 7];
    scan.clear();
    switch (op % 4) {
      case 0: {
        const std::size_t count = std::min<std::size_t>(in.u16() % 2049, in.left() / 12);
        for (std::size_t i = 0; i < count; ++i)
          scan.insert(scan.end(), {in.f32(), in.f32(), in.f32(), 0.f});
        break;
      }
      case 1: {
        const auto& base = fixture.base[in.u8() % 20];
        const std::size_t stride = 4 * (1 + in.u8() % 8);
        for (std::size_t i = 0; i + 4 <= base.size(); i += stride)
          scan.insert(scan.end(), base.begin() + static_cast<std::ptrdiff_t>(i),
                      base.begin() + static_cast<std::ptrdiff_t>(i + 4));
        for (int patches = in.u8() % 17; patches > 0 && !scan.empty(); --patches) {
          const std::size_t point = in.u16() % (scan.size() / 4);
          const std::size_t axis = in.u8() % 3;
          scan[4 * point + axis] = in.f32();
        }
        break;
      }
      case 2:
        odometry.reset();
        continue;
      default:
        scan = fixture.base[in.u8() % 20];
        break;
    }
    time += step;  // NaN stays NaN: every later frame is invalid input
    try {
      check(odometry.push(scan.data(), scan.size() / 4, 4, time));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "fuzz_stream: push() threw: %s\n", e.what());
      std::abort();
    }
  }
  return 0;
}
