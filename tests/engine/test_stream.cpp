// dslo::Odometry as a stream: no allocation in steady state, results independent of the thread
// count and of other instances running concurrently, deterministic, bad input -> a status with
// the stream's state untouched, reset().
#include <catch2/catch.hpp>

#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <limits>
#include <thread>

#include "alloc_counter.hpp"
#include "dslo/dslo.hpp"
#include "synth/synth.hpp"
#include "test_support.hpp"

namespace {

std::shared_ptr<const dslo::Model> model(const std::string& config) {
  const std::string path = dslo::test::golden_dir() + "/golden_" + config + "_weights.safetensors";
  INFO("weights: " << path);
  REQUIRE(dslo::test::file_exists(path));
  return dslo::Model::load(path);
}

// Frames [first, first + count) of the project's synthetic sequence (tools/synth), with 512
// azimuth columns (~30 000 returns a scan), x, y, z, intensity.
std::vector<std::vector<float>> scans(int count, int first = 0) {
  dslo::tools::SynthOptions options;
  options.frames = first + count;
  options.columns = 512;
  const dslo::tools::SyntheticSequence sequence(options);
  std::vector<std::vector<float>> out(static_cast<std::size_t>(count));
  for (int t = 0; t < count; ++t) sequence.scan(first + t, out[static_cast<std::size_t>(t)]);
  return out;
}

const Eigen::Isometry3d kTr = dslo::tools::synthetic_T_cam_lidar();

dslo::OdometryOptions threads(int n) {
  dslo::OdometryOptions o;
  o.num_threads = n;
  return o;
}

// T_prev_cur of every frame, as 16 doubles each.
// The stream's results, without assertions (Catch2's are not thread-safe: the two-stream test
// calls this from two threads and checks in the main one).
struct Run {
  std::vector<Eigen::Matrix4d> poses;
  std::vector<dslo::FrameStatus> statuses;
};
Run run_quietly(const std::shared_ptr<const dslo::Model>& m,
                const std::vector<std::vector<float>>& in, const dslo::OdometryOptions& options) {
  dslo::Odometry odom(m, kTr, options);
  Run out;
  for (std::size_t t = 0; t < in.size(); ++t) {
    const dslo::FrameResult r =
        odom.push(in[t].data(), in[t].size() / 4, 4, static_cast<double>(t));
    out.statuses.push_back(r.status);
    out.poses.push_back(r.T_prev_cur.matrix());
  }
  return out;
}

std::vector<Eigen::Matrix4d> run(const std::shared_ptr<const dslo::Model>& m,
                                 const std::vector<std::vector<float>>& in,
                                 const dslo::OdometryOptions& options) {
  const Run r = run_quietly(m, in, options);
  for (std::size_t t = 0; t < in.size(); ++t)
    REQUIRE(r.statuses[t] == (t == 0 ? dslo::FrameStatus::kFirstFrame : dslo::FrameStatus::kOk));
  return r.poses;
}

}  // namespace

TEST_CASE("a steady-state frame allocates nothing", "[stream]") {
  for (const std::string config : {"small", "full"}) {
    INFO("config " << config);
    const auto m = model(config);
    const auto in = scans(8);
    for (const int nt : {1, 2}) {
      dslo::Odometry odom(m, kTr, threads(nt));
      for (int t = 0; t < 4; ++t)
        REQUIRE(odom.push(in[static_cast<std::size_t>(t)].data(), in[0].size() / 4, 4, t).status !=
                dslo::FrameStatus::kInvalidInput);
      dslo::test::start_counting_allocations();
      int ok = 0;
      for (std::size_t t = 4; t < in.size(); ++t)
        ok += odom.push(in[t].data(), in[t].size() / 4, 4, 0.1).ok();
      const long allocations = dslo::test::stop_counting_allocations();
      INFO(nt << " thread(s)");
      CHECK(ok == 4);
      CHECK(allocations == 0);
    }
  }
  // The counter sees allocations inside libdslo: constructing a stream allocates its run state.
  dslo::test::start_counting_allocations();
  { dslo::Odometry probe(model("small"), kTr, threads(1)); }
  const long allocations = dslo::test::stop_counting_allocations();
  CHECK(allocations >= 10);
}

TEST_CASE("results are identical for any thread count and deterministic", "[stream]") {
  const auto m = model("full");
  const auto in = scans(4);
  const auto one = run(m, in, threads(1));
  const auto two = run(m, in, threads(2));
  const auto again = run(m, in, threads(2));
  for (std::size_t t = 0; t < in.size(); ++t) {
    CHECK(one[t] == two[t]);  // bit for bit
    CHECK(two[t] == again[t]);
  }
  CHECK(!one[1].isApprox(Eigen::Matrix4d::Identity(), 1e-12));  // a real pose was computed
}

TEST_CASE("two streams in two threads give the results each gives alone", "[stream]") {
  const auto m = model("small");
  const auto a = scans(4);
  const auto b = scans(4, 10);  // a different sequence: the same scene seen from later on
  const auto alone_a = run(m, a, threads(1));
  const auto alone_b = run(m, b, threads(1));
  Run together_a, together_b;
  std::thread ta([&] { together_a = run_quietly(m, a, threads(1)); });
  std::thread tb([&] { together_b = run_quietly(m, b, threads(1)); });
  ta.join();
  tb.join();
  REQUIRE(together_a.poses.size() == a.size());
  REQUIRE(together_b.poses.size() == b.size());
  for (std::size_t t = 0; t < a.size(); ++t) {
    CHECK(together_a.poses[t] == alone_a[t]);
    CHECK(together_b.poses[t] == alone_b[t]);
    CHECK(together_a.statuses[t] == together_b.statuses[t]);
  }
}

TEST_CASE("bad input returns a status and leaves the stream as it was", "[stream]") {
  const auto m = model("small");
  const auto in = scans(4);
  const auto clean = run(m, in, threads(2));

  dslo::Odometry odom(m, kTr, threads(2));
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<float> all_nan(400, nan);
  std::vector<float> far_away(400, 500.f);  // every point cropped
  auto check_rejected = [&](int frame) {
    INFO("after frame " << frame);
    CHECK(odom.push(nullptr, 10, 4, 0.0).status == dslo::FrameStatus::kInvalidInput);
    CHECK(odom.push(in[0].data(), in[0].size() / 4, 2, 0.0).status ==
          dslo::FrameStatus::kInvalidInput);
    CHECK(odom.push(in[0].data(), in[0].size() / 4, 4, std::nan("")).status ==
          dslo::FrameStatus::kInvalidInput);
    CHECK(odom.push(in[0].data(), 0, 4, 0.0).status == dslo::FrameStatus::kEmptyFrame);
    CHECK(odom.push(nullptr, 0, 4, 0.0).status == dslo::FrameStatus::kEmptyFrame);
    CHECK(odom.push(all_nan.data(), 100, 4, 0.0).status == dslo::FrameStatus::kEmptyFrame);
    const dslo::FrameResult r = odom.push(far_away.data(), 100, 4, 0.0);
    CHECK(r.status == dslo::FrameStatus::kEmptyFrame);
    CHECK(r.points_in == 100);
    CHECK(r.points_kept == 0);
  };
  for (std::size_t t = 0; t < in.size(); ++t) {
    check_rejected(static_cast<int>(t));
    // NaN points are dropped: interleaving them does not change the pose.
    std::vector<float> with_nans;
    for (std::size_t i = 0; i < in[t].size(); i += 4) {
      with_nans.insert(with_nans.end(), in[t].begin() + static_cast<std::ptrdiff_t>(i),
                       in[t].begin() + static_cast<std::ptrdiff_t>(i + 4));
      if (i % 40 == 0) with_nans.insert(with_nans.end(), {nan, 1.f, 2.f, 0.f});
    }
    const dslo::FrameResult r =
        odom.push(with_nans.data(), with_nans.size() / 4, 4, static_cast<double>(t));
    CHECK(r.status == (t == 0 ? dslo::FrameStatus::kFirstFrame : dslo::FrameStatus::kOk));
    CHECK(r.T_prev_cur.matrix() == clean[t]);
    CHECK(odom.frames_since_reset() == t + 1);
  }
}

TEST_CASE("reset() starts a new sequence", "[stream]") {
  const auto m = model("small");
  const auto in = scans(3);
  const auto fresh = run(m, in, threads(2));
  dslo::Odometry odom(m, kTr, threads(2));
  // Some other sequence first.
  for (const auto& s : scans(3, 20)) (void)odom.push(s.data(), s.size() / 4, 4, 0.0);
  odom.reset();
  CHECK(odom.frames_since_reset() == 0);
  Eigen::Isometry3d world = Eigen::Isometry3d::Identity();
  for (std::size_t t = 0; t < in.size(); ++t) {
    const dslo::FrameResult r = odom.push(in[t].data(), in[t].size() / 4, 4, 1.0);
    CHECK(r.status == (t == 0 ? dslo::FrameStatus::kFirstFrame : dslo::FrameStatus::kOk));
    CHECK(r.init == (t == 0   ? dslo::InitSource::kNone
                     : t == 1 ? dslo::InitSource::kCoarse
                              : dslo::InitSource::kSequential));
    CHECK(r.T_prev_cur.matrix() == fresh[t]);
    // Decision 10: the global pose chains the relative ones.
    world = world * r.T_prev_cur;
    CHECK(r.T_world_cur.matrix().isApprox(world.matrix(), 1e-12));
    CHECK(r.timestamp == 1.0);
  }
}

TEST_CASE("ball-query grouping (a config alternative) runs allocation-free and thread-independent",
          "[stream]") {
  // The small golden weights with every level grouped by ball query instead of kNN.
  dslo::test::WeightsWriter w;
  w.tensors = dslo::test::read_tensors(
      dslo::test::golden_dir() + "/golden_small_weights.safetensors", &w.metadata);
  auto config = nlohmann::json::parse(w.metadata.at("dslo_config"));
  const double radii[4] = {1.0, 2.0, 4.0, 8.0};
  for (int l = 0; l < 4; ++l) {
    config["levels"][static_cast<std::size_t>(l)]["grouping"] = "ball";
    config["levels"][static_cast<std::size_t>(l)]["radius"] = radii[l];
  }
  w.metadata["dslo_config"] = config.dump();
  const std::string path = std::string(DSLO_TEST_SCRATCH_DIR) + "/ball.safetensors";
  dslo::test::write_file(path, w.bytes());
  const auto m = dslo::Model::load(path);
  REQUIRE(m->config().levels[2].grouping == dslo::Grouping::kBall);
  const auto in = scans(6);
  const auto one = run(m, in, threads(1));
  const auto two = run(m, in, threads(2));
  for (std::size_t t = 0; t < in.size(); ++t) {
    CHECK(one[t] == two[t]);
    CHECK(one[t].allFinite());
  }
  dslo::Odometry odom(m, kTr, threads(2));
  for (std::size_t t = 0; t < 3; ++t) (void)odom.push(in[t].data(), in[t].size() / 4, 4, 0.0);
  dslo::test::start_counting_allocations();
  for (std::size_t t = 3; t < in.size(); ++t)
    CHECK(odom.push(in[t].data(), in[t].size() / 4, 4, 0.0).ok());
  const long allocations = dslo::test::stop_counting_allocations();
  CHECK(allocations == 0);
}

TEST_CASE("sequential init is scaled to the pair's interval only when a frame is missing",
          "[stream]") {
  const auto m = model("small");
  const auto in = scans(5);
  auto push_all = [&](bool scale, const std::vector<double>& stamps,
                      const std::vector<std::size_t>& frames) {
    dslo::OdometryOptions o = threads(1);
    o.scale_init = scale;
    dslo::Odometry odom(m, kTr, o);
    std::vector<dslo::FrameResult> out;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      const auto& s = in[frames[i]];
      out.push_back(odom.push(s.data(), s.size() / 4, 4, stamps[i]));
    }
    return out;
  };
  // A regular stream with the jitter of a real sensor (here up to 20 %): the paper's init, the
  // same poses with the option on and off.
  const std::vector<double> jittered = {0.0, 0.1, 0.21, 0.3, 0.41};
  const auto on = push_all(true, jittered, {0, 1, 2, 3, 4});
  const auto off = push_all(false, jittered, {0, 1, 2, 3, 4});
  for (std::size_t t = 2; t < on.size(); ++t) {
    CHECK(on[t].init == dslo::InitSource::kSequential);
    CHECK(on[t].T_prev_cur.matrix() == off[t].T_prev_cur.matrix());
  }
  // Frame 2 missing: the pair (1, 3) spans twice the interval of (0, 1).
  const std::vector<double> gap = {0.0, 0.1, 0.3, 0.4};
  const auto scaled = push_all(true, gap, {0, 1, 3, 4});
  const auto unscaled = push_all(false, gap, {0, 1, 3, 4});
  REQUIRE(scaled[2].status == dslo::FrameStatus::kOk);
  CHECK(scaled[2].init == dslo::InitSource::kSequentialScaled);
  CHECK(unscaled[2].init == dslo::InitSource::kSequential);
  CHECK(scaled[2].T_prev_cur.matrix() != unscaled[2].T_prev_cur.matrix());
  // ... and the next pair, (3, 4), is back to one interval after two: scaled by 1/2.
  CHECK(scaled[3].init == dslo::InitSource::kSequentialScaled);
}

TEST_CASE("mirror_average makes the stream exactly left-right symmetric", "[stream][mirror]") {
  // A mounting without lever arm or tilt, so that mirroring the sensor's y mirrors the camera
  // frame's x exactly (camera x = -sensor y) and the preprocessed points are exact mirrors.
  Eigen::Isometry3d Tr = Eigen::Isometry3d::Identity();
  Tr.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  const Eigen::Matrix4d M = Eigen::Vector4d(-1, 1, 1, 1).asDiagonal();
  const auto m = model("small");
  const auto in = scans(6);
  auto mirrored = in;
  for (auto& s : mirrored)
    for (std::size_t i = 1; i < s.size(); i += 4) s[i] = -s[i];
  auto stream = [&](const std::vector<std::vector<float>>& scans_in, bool mirror, int nt) {
    dslo::OdometryOptions o = threads(nt);
    o.mirror_average = mirror;
    dslo::Odometry odom(m, Tr, o);
    std::vector<Eigen::Matrix4d> out;
    for (std::size_t t = 0; t < scans_in.size(); ++t) {
      const auto& s = scans_in[t];
      const dslo::FrameResult r =
          odom.push(s.data(), s.size() / 4, 4, 0.1 * static_cast<double>(t));
      REQUIRE(r.status == (t == 0 ? dslo::FrameStatus::kFirstFrame : dslo::FrameStatus::kOk));
      out.push_back(r.T_prev_cur.matrix());
    }
    return out;
  };
  const auto plain = stream(in, false, 1), plain_mirrored = stream(mirrored, false, 1);
  const auto avg = stream(in, true, 1), avg_two = stream(in, true, 2),
             avg_mirrored = stream(mirrored, true, 2);
  int asymmetric = 0;
  for (std::size_t t = 1; t < in.size(); ++t) {
    INFO("frame " << t);
    // The mirrored scans give the mirrored motion, bit for bit, at any thread count.
    CHECK(avg_mirrored[t] == M * avg[t] * M);
    CHECK(avg_two[t] == avg[t]);
    // The weights alone are not symmetric (else this test could not fail) ...
    asymmetric += plain_mirrored[t] != M * plain[t] * M;
    // ... and the average lies between the single pass and its mirrored view.
    CHECK(avg[t] != plain[t]);
    const double d_avg = (avg[t].topRightCorner<3, 1>() - plain[t].topRightCorner<3, 1>()).norm();
    const Eigen::Vector3d back = (M * plain_mirrored[t] * M).topRightCorner<3, 1>();
    CHECK(d_avg == Approx(0.5 * (back - plain[t].topRightCorner<3, 1>()).norm()).epsilon(1e-3));
  }
  CHECK(asymmetric == static_cast<int>(in.size()) - 1);
}

TEST_CASE("mirror_average runs allocation-free", "[stream][mirror]") {
  const auto m = model("full");
  const auto in = scans(7);
  dslo::OdometryOptions o = threads(2);
  o.mirror_average = true;
  dslo::Odometry odom(m, kTr, o);
  for (std::size_t t = 0; t < 3; ++t)
    REQUIRE(odom.push(in[t].data(), in[t].size() / 4, 4, 0.1 * static_cast<double>(t)).status !=
            dslo::FrameStatus::kInvalidInput);
  dslo::test::start_counting_allocations();
  int ok = 0;
  for (std::size_t t = 3; t < in.size(); ++t)
    ok += odom.push(in[t].data(), in[t].size() / 4, 4, 0.1 * static_cast<double>(t)).ok();
  const long allocations = dslo::test::stop_counting_allocations();
  CHECK(ok == 4);
  CHECK(allocations == 0);
}
