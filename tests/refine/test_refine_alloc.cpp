// The refinement stage allocates nothing in steady state (after its first frames), at 1 and 2
// threads: every operator new and malloc-family call of the process is counted, as in
// tests/engine/test_stream.cpp.
#include <catch2/catch.hpp>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <new>

#include "refine/lie.hpp"
#include "refine/refiner.hpp"
#include "scene.hpp"

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
inline void note_allocation() {
  if (g_counting.load(std::memory_order_relaxed))
    g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t n) {
  note_allocation();
  return __libc_malloc(n);
}
void* calloc(std::size_t count, std::size_t n) {
  note_allocation();
  return __libc_calloc(count, n);
}
void* realloc(void* p, std::size_t n) {
  note_allocation();
  return __libc_realloc(p, n);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t n) {
  note_allocation();
  *out = __libc_memalign(alignment, n);
  return *out != nullptr ? 0 : ENOMEM;
}
void* aligned_alloc(std::size_t alignment, std::size_t n) {
  note_allocation();
  return __libc_memalign(alignment, n);
}
}
void* operator new(std::size_t n) {
  note_allocation();
  if (void* p = __libc_malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t) noexcept { __libc_free(p); }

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
    g_allocations = 0;
    g_counting = true;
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
    g_counting = false;
    INFO("threads " << threads);
    CHECK(g_allocations.load() == 0);
  }
}
