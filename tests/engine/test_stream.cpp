// dslo::Odometry as a stream: no allocation in steady state, results independent of the thread
// count and of other instances running concurrently, deterministic, bad input -> a status with
// the stream's state untouched, reset().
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
      g_allocations = 0;
      g_counting = true;
      int ok = 0;
      for (std::size_t t = 4; t < in.size(); ++t)
        ok += odom.push(in[t].data(), in[t].size() / 4, 4, 0.1).ok();
      g_counting = false;
      INFO(nt << " thread(s)");
      CHECK(ok == 4);
      CHECK(g_allocations.load() == 0);
    }
  }
  // The counter sees allocations inside libdslo: constructing a stream allocates its run state.
  g_allocations = 0;
  g_counting = true;
  { dslo::Odometry probe(model("small"), kTr, threads(1)); }
  g_counting = false;
  CHECK(g_allocations.load() >= 10);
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
  g_allocations = 0;
  g_counting = true;
  for (std::size_t t = 3; t < in.size(); ++t)
    CHECK(odom.push(in[t].data(), in[t].size() / 4, 4, 0.0).ok());
  g_counting = false;
  CHECK(g_allocations.load() == 0);
}
