// dslo::Odometry with the scan-to-map refinement (OdometryOptions::refine, docs/refinement.md):
// off by default, no allocation in steady state (after the network and alone, at 1 and 2
// threads), results independent of the thread count, a report on every frame, reset().
#include <catch2/catch.hpp>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <limits>
#include <new>
#include <thread>

#include "dslo/dslo.hpp"
#include "synth/synth.hpp"
#include "test_support.hpp"

// ---- allocation counting: every operator new and malloc-family call of the process ----------
namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
inline void note_allocation() {
  if (g_counting.load(std::memory_order_relaxed))
    g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define DSLO_TEST_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define DSLO_TEST_SANITIZED 1
#endif
#endif

#if defined(DSLO_TEST_SANITIZED)
// Under ASan or TSan the sanitizer's allocator serves every malloc and operator new of the
// process, and replacing them would bypass its bookkeeping (an alloc-dealloc mismatch under
// ASan, a crash under TSan): count through its allocation hook instead (sanitizer_common's
// allocator interface; GCC ships the runtime but not the header).
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*,
                                                                             std::size_t),
                                                         void (*free_hook)(const volatile void*));
namespace {
void on_malloc(const volatile void*, std::size_t) { note_allocation(); }
void on_free(const volatile void*) {}
const int g_hooks_installed = __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free);
}  // namespace
#else
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
// Interposed for the whole process (libdslo.so and libgomp included): glibc routes through these.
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
// Every form of operator new and delete is replaced, so that no allocation reaches the library's
// own operator new and is then freed here (or the other way round).
namespace {
void* counted_new(std::size_t n, std::size_t alignment) noexcept {
  note_allocation();
  if (n == 0) n = 1;
  return alignment <= alignof(std::max_align_t) ? __libc_malloc(n) : __libc_memalign(alignment, n);
}
void* counted_new_or_throw(std::size_t n, std::size_t alignment) {
  if (void* p = counted_new(n, alignment)) return p;
  throw std::bad_alloc();
}
}  // namespace
void* operator new(std::size_t n) { return counted_new_or_throw(n, 0); }
void* operator new[](std::size_t n) { return counted_new_or_throw(n, 0); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept { return counted_new(n, 0); }
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept { return counted_new(n, 0); }
void* operator new(std::size_t n, std::align_val_t a) {
  return counted_new_or_throw(n, static_cast<std::size_t>(a));
}
void* operator new[](std::size_t n, std::align_val_t a) {
  return counted_new_or_throw(n, static_cast<std::size_t>(a));
}
void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_new(n, static_cast<std::size_t>(a));
}
void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_new(n, static_cast<std::size_t>(a));
}
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  __libc_free(p);
}
#endif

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
          g_allocations = 0;
          g_counting = true;
        }
        results.push_back(
            odom.push(in[t].data(), in[t].size() / 4, 4, 0.1 * static_cast<double>(t)));
      }
      g_counting = false;
      INFO("threads " << threads);
      CHECK(g_allocations.load() == 0);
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
