// dslo::Odometry with the scan-to-map refinement (OdometryOptions::refine, docs/refinement.md):
// off by default, no allocation in steady state (after the network and alone, at 1 and 2
// threads), results independent of the thread count, a report on every frame, reset().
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

std::shared_ptr<const dslo::Model> small_model() {
  const std::string path = dslo::test::golden_dir() + "/golden_small_weights.safetensors";
  REQUIRE(dslo::test::file_exists(path));
  return dslo::Model::load(path);
}

// Frames of the project's synthetic sequence (tools/synth), 512 azimuth columns.
std::vector<std::vector<float>> scans(int count) {
  dslo::tools::SynthOptions options;
  options.frames = count;
  options.columns = 512;
  const dslo::tools::SyntheticSequence sequence(options);
  std::vector<std::vector<float>> out(static_cast<std::size_t>(count));
  for (int t = 0; t < count; ++t) sequence.scan(t, out[static_cast<std::size_t>(t)]);
  return out;
}

const Eigen::Isometry3d kTr = dslo::tools::synthetic_T_cam_lidar();

dslo::OdometryOptions refined(int threads, dslo::RefinePrior prior) {
  dslo::OdometryOptions o;
  o.num_threads = threads;
  o.refine.enabled = true;
  o.refine.prior = prior;
  o.refine.deskew = false;  // the synthetic scans are instantaneous
  return o;
}

std::vector<dslo::FrameResult> run(const std::shared_ptr<const dslo::Model>& m,
                                   const std::vector<std::vector<float>>& in,
                                   const dslo::OdometryOptions& options) {
  dslo::Odometry odom(m, kTr, options);
  std::vector<dslo::FrameResult> out;
  for (std::size_t t = 0; t < in.size(); ++t)
    out.push_back(odom.push(in[t].data(), in[t].size() / 4, 4, 0.1 * static_cast<double>(t)));
  return out;
}

}  // namespace

TEST_CASE("refinement is off by default and reports kOff", "[stream][refine]") {
  const auto m = small_model();
  const auto in = scans(3);
  for (const auto& r : run(m, in, dslo::OdometryOptions{})) {
    CHECK(r.refine.status == dslo::RefineStatus::kOff);
    CHECK(r.timings.refine == 0.0);
  }
}

TEST_CASE("refinement after the network and alone: allocation-free, thread-independent",
          "[stream][refine]") {
  const auto m = small_model();
  const auto in = scans(12);
  for (const auto prior : {dslo::RefinePrior::kNetwork, dslo::RefinePrior::kConstantVelocity}) {
    const bool network = prior == dslo::RefinePrior::kNetwork;
    INFO((network ? "network prior" : "constant velocity, network off"));
    std::vector<std::vector<dslo::FrameResult>> by_threads;
    for (const int threads : {1, 2}) {
      dslo::Odometry odom(m, kTr, refined(threads, prior));
      std::vector<dslo::FrameResult> results;
      results.reserve(in.size());  // no allocation of the test's own inside the window
      for (std::size_t t = 0; t < in.size(); ++t) {
        if (t == 4) {
          dslo::test::start_counting_allocations();
        }
        results.push_back(
            odom.push(in[t].data(), in[t].size() / 4, 4, 0.1 * static_cast<double>(t)));
      }
      const long allocations = dslo::test::stop_counting_allocations();
      INFO("threads " << threads);
      CHECK(allocations == 0);
      by_threads.push_back(results);
    }
    for (std::size_t t = 0; t < in.size(); ++t) {
      const dslo::FrameResult& r = by_threads[0][t];
      INFO("frame " << t << ": " << dslo::to_string(r.status) << ", refinement "
                    << dslo::to_string(r.refine.status));
      CHECK(r.T_world_cur.matrix().allFinite());
      CHECK(r.T_world_cur.matrix() == by_threads[1][t].T_world_cur.matrix());
      CHECK(r.refine.status == by_threads[1][t].refine.status);
      if (t == 0) {
        CHECK(r.status == dslo::FrameStatus::kFirstFrame);
        CHECK(r.refine.status == dslo::RefineStatus::kMapStarted);
        CHECK(r.T_world_cur.matrix() == Eigen::Matrix4d::Identity());
      } else {
        // The untrained test model's poses are no prior: the frames are registered from
        // constant velocity (a retry), or fall back; the synthetic street is well constrained.
        CHECK(r.refine.status == dslo::RefineStatus::kApplied);
        CHECK(r.refine.map_voxels > 0);
        CHECK(r.timings.refine > 0.0);
      }
      if (!network) CHECK(r.timings.pyramid == 0.0);  // the network is not run
    }
  }
}

TEST_CASE("refinement: the poses follow the synthetic ground truth, reset starts a new map",
          "[stream][refine]") {
  const auto m = small_model();
  dslo::tools::SynthOptions options;
  options.frames = 10;
  options.columns = 512;
  const dslo::tools::SyntheticSequence sequence(options);
  dslo::Odometry odom(m, kTr, refined(1, dslo::RefinePrior::kConstantVelocity));
  std::vector<float> scan;
  for (int t = 0; t < options.frames; ++t) {
    sequence.scan(t, scan);
    const auto r = odom.push(scan.data(), scan.size() / 4, 4, 0.1 * t);
    // Ground truth in the KITTI convention, as T_world_cur.
    const Eigen::Matrix4d gt = sequence.ground_truth(t);
    INFO("frame " << t);
    CHECK((r.T_world_cur.translation() - gt.topRightCorner<3, 1>()).norm() < 0.05);
  }
  odom.reset();
  sequence.scan(5, scan);
  const auto r = odom.push(scan.data(), scan.size() / 4, 4, 0.5);
  CHECK(r.status == dslo::FrameStatus::kFirstFrame);
  CHECK(r.refine.status == dslo::RefineStatus::kMapStarted);
  CHECK(r.T_world_cur.matrix() == Eigen::Matrix4d::Identity());
}
