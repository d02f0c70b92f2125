// The refinement stage allocates nothing in steady state (after its first frames), at 1 and 2
// threads: every operator new and malloc-family call of the process is counted
// (tests/alloc_counter.hpp).
#include <catch2/catch.hpp>

#include <cstdlib>

#include "alloc_counter.hpp"
#include "refine/lie.hpp"
#include "refine/refiner.hpp"
#include "scene.hpp"

namespace rt = dslo::refine::test;

TEST_CASE("a steady-state refinement frame allocates nothing", "[refine][alloc]") {
  const rt::Scene scene = rt::street();
  rt::SensorModel sensor;
  sensor.columns = 512;
  std::vector<std::vector<float>> scans;
  Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
  step.translation().x() = 1.0;
  for (int k = 0; k < 10; ++k) {
    const Eigen::Isometry3d P = rt::sensor_pose(k, 0, 0);
    scans.push_back(rt::scan(
        scene, sensor, [&](double) { return P; }, 3 + k));
  }
  for (const int threads : {1, 2}) {
    dslo::RefineOptions o;
    o.enabled = true;
    o.map_capacity = 1 << 15;
    dslo::refine::Refiner refiner(o, threads);
    for (int k = 0; k < 4; ++k) refiner.process(scans[k].data(), scans[k].size() / 4, 4, step, 1);
    dslo::test::start_counting_allocations();
    for (int k = 4; k < 10; ++k) {
      const auto r = refiner.process(scans[k].data(), scans[k].size() / 4, 4, step, 1);
      CHECK(r.status == dslo::RefineStatus::kApplied);
    }
    // A fallback, a constant-velocity prior and a reset frame too.
    Eigen::Isometry3d bad = step;
    bad.translation().x() = 1e300 * 1e300;
    refiner.process(scans[9].data(), scans[9].size() / 4, 4, bad, 1);
    refiner.process(scans[9].data(), scans[9].size() / 4, 4, refiner.constant_velocity(1), 1);
    refiner.reset();
    refiner.process(scans[0].data(), scans[0].size() / 4, 4, step, 1);
    const long allocations = dslo::test::stop_counting_allocations();
    INFO("threads " << threads);
    CHECK(allocations == 0);
  }
}
