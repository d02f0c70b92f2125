// The per-frame health check of dslo::Odometry (include/dslo/odometry.hpp "Frame health";
// issue 10, defects 1, 2, 5, 6): a frame that fails gets its own status and the
// constant-velocity guess, never ok with a NaN or an absurd pose, and the stream goes on exactly
// as if the frame had not been pushed.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "dslo/dslo.hpp"
#include "synth/synth.hpp"
#include "test_support.hpp"

namespace {

using dslo::FrameStatus;
using Scan = std::vector<float>;

const Eigen::Isometry3d kTr = dslo::tools::synthetic_T_cam_lidar();

std::shared_ptr<const dslo::Model> default_model() {
  return dslo::Model::load(std::string(DSLO_MODELS_DIR) + "/dslo_default.safetensors");
}

// Frames [0, count) of the project's synthetic sequence (10 m/s, 10 Hz), ~5 600 points kept.
std::vector<Scan> scans(int count) {
  dslo::tools::SynthOptions options;
  options.frames = count;
  options.columns = 512;
  const dslo::tools::SyntheticSequence sequence(options);
  std::vector<Scan> out(static_cast<std::size_t>(count));
  for (int t = 0; t < count; ++t) sequence.scan(t, out[static_cast<std::size_t>(t)]);
  return out;
}

dslo::OdometryOptions one_thread() {
  dslo::OdometryOptions o;
  o.num_threads = 1;
  return o;
}

dslo::FrameResult push(dslo::Odometry& odom, const Scan& scan, double timestamp) {
  return odom.push(scan.data(), scan.size() / 4, 4, timestamp);
}

bool finite(const dslo::Isometry3& T) { return T.matrix().allFinite(); }

// The weights of `path` with one edit, written to the scratch folder and loaded.
std::shared_ptr<const dslo::Model> edited_model(
    const std::string& name, const std::function<void(dslo::test::WeightsWriter&)>& edit) {
  dslo::test::WeightsWriter w;
  w.tensors = dslo::test::read_tensors(
      std::string(DSLO_TEST_DATA_DIR) + "/golden_small_weights.safetensors", &w.metadata);
  edit(w);
  const std::string path = std::string(DSLO_TEST_SCRATCH_DIR) + "/" + name + ".safetensors";
  dslo::test::write_file(path, w.bytes());
  return dslo::Model::load(path);
}

// Pushes `good` with `bad` inserted before good[at]; checks that the bad frame gets `status` and
// the guess, and that every later frame equals, bit for bit, a stream that never saw it.
void check_dropped(const std::shared_ptr<const dslo::Model>& m, const std::vector<Scan>& good,
                   std::size_t at, const Scan& bad, FrameStatus status,
                   const dslo::OdometryOptions& options = one_thread()) {
  dslo::Odometry clean(m, kTr, options), odom(m, kTr, options);
  Eigen::Matrix4d last_world = Eigen::Matrix4d::Identity(), last_motion = last_world;
  for (std::size_t t = 0; t < good.size(); ++t) {
    INFO("frame " << t);
    if (t == at) {
      const dslo::FrameResult r = push(odom, bad, 0.1 * static_cast<double>(t) - 0.05);
      CHECK(r.status == status);
      CHECK(!r.ok());
      // The guess: the last accepted one-frame motion, chained onto the previous global pose.
      CHECK(r.T_prev_cur.matrix() == last_motion);
      CHECK(r.T_world_cur.matrix().isApprox(last_world * last_motion, 1e-12));
      CHECK(odom.frames_since_reset() == t);  // not cached
    }
    const dslo::FrameResult want = push(clean, good[t], 0.1 * static_cast<double>(t));
    const dslo::FrameResult got = push(odom, good[t], 0.1 * static_cast<double>(t));
    REQUIRE(want.status == (t == 0 ? FrameStatus::kFirstFrame : FrameStatus::kOk));
    CHECK(got.status == want.status);
    CHECK(got.init == want.init);
    CHECK(got.T_prev_cur.matrix() == want.T_prev_cur.matrix());
    CHECK(got.T_world_cur.matrix() == want.T_world_cur.matrix());
    last_world = got.T_world_cur.matrix();
    if (t > 0) last_motion = got.T_prev_cur.matrix();
  }
}

}  // namespace

TEST_CASE("a sparse frame with absurd points does not poison the stream", "[robustness]") {
  // Defect 1: a 148-point scan (30 survive the crop, a few at +-1e37 or NaN) got a 390 m step
  // with status ok, and sequential initialisation carried it into every later frame.
  const auto m = default_model();
  const auto good = scans(7);
  Scan sparse;
  const Scan& source = good[4];
  for (std::size_t i = 0; i < source.size() && sparse.size() < 4 * 140; i += 4 * 211)
    sparse.insert(sparse.end(), source.begin() + static_cast<std::ptrdiff_t>(i),
                  source.begin() + static_cast<std::ptrdiff_t>(i + 4));
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (const float v : {1e37f, -1e37f, nan})
    sparse.insert(sparse.end(), {0.5f, 0.2f, v, 0.f, v, -0.3f, 1.f, 0.f});
  check_dropped(m, good, 4, sparse, FrameStatus::kTooFewPoints);

  // With a permissive minimum the sparse points pass, but one 1000 km above the sensor (the crop
  // bounds only x and z) makes the frame degenerate. (The +-1e37 above are cropped: Tr's
  // rotation spreads them into x and z.)
  dslo::OdometryOptions permissive = one_thread();
  permissive.min_points = 10;
  const Eigen::Vector3d up = kTr.inverse() * Eigen::Vector3d(0.5, -1e6, 10.0);
  sparse.insert(sparse.end(), {static_cast<float>(up.x()), static_cast<float>(up.y()),
                               static_cast<float>(up.z()), 0.f});
  check_dropped(m, good, 4, sparse, FrameStatus::kDegenerate, permissive);
}

TEST_CASE("degenerate frames get a named status, never ok with a false rotation", "[robustness]") {
  // Defect 5: one point, one point repeated 112k times, every point at the origin or at 1e-30
  // got status ok with 11-19 deg of rotation.
  const auto m = default_model();
  const auto good = scans(5);
  auto repeated = [](std::size_t n, float x, float y, float z, float step = 0.f) {
    Scan s;
    for (std::size_t i = 0; i < n; ++i)
      s.insert(s.end(), {x + step * static_cast<float>(i), y, z, 0.f});
    return s;
  };
  check_dropped(m, good, 2, repeated(1, 5.f, 1.f, 0.f), FrameStatus::kTooFewPoints);
  check_dropped(m, good, 2, repeated(112000, 5.f, 1.f, 0.f), FrameStatus::kDegenerate);
  check_dropped(m, good, 2, repeated(2000, 0.f, 0.f, 0.f), FrameStatus::kDegenerate);
  check_dropped(m, good, 2, repeated(2000, 1e-30f, 1e-30f, 1e-30f), FrameStatus::kDegenerate);
  // Distinct points, but spread over 2e-27 m.
  check_dropped(m, good, 2, repeated(2000, 0.f, 0.f, 0.f, 1e-30f), FrameStatus::kDegenerate);
  // Enough points, but only 300 distinct ones (the default model's minimum is 512).
  Scan few_distinct;
  for (int copy = 0; copy < 20; ++copy)
    few_distinct.insert(few_distinct.end(), good[2].begin(), good[2].begin() + 4 * 300);
  check_dropped(m, good, 2, few_distinct, FrameStatus::kDegenerate);
}

TEST_CASE("a non-finite pose or pyramid is kNonFinite, never ok with a NaN", "[robustness]") {
  // Defect 2 at run time: weights within the load limits can still overflow. A zero rotation
  // head normalises 0 / 0 (NaN); pyramid weights of 9e5 overflow the features to infinity.
  const auto good = scans(6);
  const auto nan_pose = edited_model("nan_pose", [](dslo::test::WeightsWriter& w) {
    for (const char* name : {"head.l0.rotation.weight", "head.l0.rotation.bias"})
      for (float& v : w.tensors[name].f32) v = 0.f;
  });
  dslo::Odometry odom(nan_pose, kTr, one_thread());
  CHECK(push(odom, good[0], 0.0).status == FrameStatus::kFirstFrame);
  for (std::size_t t = 1; t < good.size(); ++t) {
    INFO("frame " << t);
    const dslo::FrameResult r = push(odom, good[t], 0.1 * static_cast<double>(t));
    CHECK(r.status == FrameStatus::kNonFinite);
    CHECK(finite(r.T_prev_cur));
    CHECK(finite(r.T_world_cur));
    CHECK(r.T_world_cur.matrix() == Eigen::Matrix4d::Identity());  // no motion known yet
  }
  // Every pair failed against frame 0: after max_rejections (3) in a row, frame 3 became the
  // reference, so frames 1, 2, 4 were dropped and 0 and 3 cached.
  CHECK(odom.frames_since_reset() == 2);

  const auto inf_features = edited_model("inf_features", [](dslo::test::WeightsWriter& w) {
    for (auto& [name, t] : w.tensors)
      if (name.rfind("pyramid.", 0) == 0)
        for (float& v : t.f32) v = 9e5f;
  });
  dslo::Odometry odom2(inf_features, kTr, one_thread());
  for (std::size_t t = 0; t < 3; ++t) {
    const dslo::FrameResult r = push(odom2, good[t], 0.1 * static_cast<double>(t));
    CHECK(r.status == FrameStatus::kNonFinite);
    CHECK(finite(r.T_world_cur));
  }
  CHECK(odom2.frames_since_reset() == 0);  // a non-finite pyramid is never cached
}

TEST_CASE("implausible motion is refused against the timestamps or a frame interval",
          "[robustness]") {
  const auto m = default_model();
  const auto good = scans(6);
  // The synthetic car drives 1 m a frame (10 m/s at 10 Hz): implausible at 5 m/s.
  dslo::OdometryOptions slow = one_thread();
  slow.max_speed = 5.0;
  dslo::Odometry odom(m, kTr, slow);
  const FrameStatus want[] = {FrameStatus::kFirstFrame,        FrameStatus::kImplausibleMotion,
                              FrameStatus::kImplausibleMotion, FrameStatus::kImplausibleMotion,
                              FrameStatus::kImplausibleMotion, FrameStatus::kImplausibleMotion};
  for (std::size_t t = 0; t < good.size(); ++t) {
    INFO("frame " << t);
    const dslo::FrameResult r = push(odom, good[t], 0.1 * static_cast<double>(t));
    CHECK(r.status == want[t]);
    CHECK(r.T_world_cur.matrix() == Eigen::Matrix4d::Identity());
  }
  CHECK(odom.frames_since_reset() == 2);  // frame 0, then frame 3 after three rejections

  // Equal timestamps: the bound is max_speed * frame_interval a frame (here 15 m/s * 0.05 s).
  dslo::OdometryOptions per_frame = one_thread();
  per_frame.max_speed = 15.0;
  per_frame.frame_interval = 0.05;
  dslo::Odometry odom2(m, kTr, per_frame);
  CHECK(push(odom2, good[0], 7.0).status == FrameStatus::kFirstFrame);
  CHECK(push(odom2, good[1], 7.0).status == FrameStatus::kImplausibleMotion);
  // With timestamps 0.1 s apart the same motion is plausible.
  dslo::Odometry odom3(m, kTr, per_frame);
  CHECK(push(odom3, good[0], 0.0).status == FrameStatus::kFirstFrame);
  CHECK(push(odom3, good[1], 0.1).status == FrameStatus::kOk);

  // A finite but absurd head (a 10 km translation bias, within the load limit) is never ok.
  const auto far = edited_model("far", [](dslo::test::WeightsWriter& w) {
    w.tensors["head.l0.translation.bias"].f32[2] = 1e4f;
  });
  dslo::Odometry odom4(far, kTr, one_thread());
  CHECK(push(odom4, good[0], 0.0).status == FrameStatus::kFirstFrame);
  const dslo::FrameResult r = push(odom4, good[1], 0.1);
  CHECK(r.status == FrameStatus::kImplausibleMotion);
  CHECK(r.T_world_cur.matrix() == Eigen::Matrix4d::Identity());
}

TEST_CASE("a T_cam_lidar finite as a double but not as a float is refused", "[robustness]") {
  // Defect 6: a Tr translation of 1e300 was accepted and every frame came out empty.
  const auto m = default_model();
  Eigen::Isometry3d T = kTr;
  T.translation().x() = 1e300;
  CHECK_THROWS_WITH(dslo::Odometry(m, T),
                    Catch::Contains("T_cam_lidar(0, 3) = 1e+300 is not finite in float32"));
  T = kTr;
  T.translation().z() = 2000.0;
  CHECK_THROWS_WITH(dslo::Odometry(m, T), Catch::Contains("beyond 1000 m"));
  T = kTr;
  T.linear() *= 2.0;
  CHECK_THROWS_WITH(dslo::Odometry(m, T), Catch::Contains("is not a rotation"));
  dslo::OdometryOptions bad;
  bad.max_speed = -1;
  CHECK_THROWS_WITH(dslo::Odometry(m, kTr, bad), Catch::Contains("max_speed"));
  bad = {};
  bad.max_rejections = 0;
  CHECK_THROWS_WITH(dslo::Odometry(m, kTr, bad), Catch::Contains("max_rejections"));
}

TEST_CASE("duplicate points among enough distinct ones are fine", "[robustness]") {
  // No-return points reported as (0, 0, 0) are common; they must not make a frame degenerate,
  // even with a min_points above num_points (the distinct count asks for levels[0].points).
  const auto m = default_model();
  const auto good = scans(3);
  dslo::OdometryOptions strict = one_thread();
  strict.min_points = 5000;  // the default model samples num_points = 2048
  dslo::Odometry odom(m, kTr, strict);
  for (std::size_t t = 0; t < good.size(); ++t) {
    Scan with_zeros = good[t];
    for (int i = 0; i < 400; ++i) with_zeros.insert(with_zeros.end(), {0.f, 0.f, 0.f, 0.f});
    const dslo::FrameResult r = push(odom, with_zeros, 0.1 * static_cast<double>(t));
    INFO("frame " << t << ", " << r.points_kept << " points kept");
    CHECK(r.status == (t == 0 ? FrameStatus::kFirstFrame : FrameStatus::kOk));
  }
}
