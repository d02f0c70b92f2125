// Steady-state kernel calls allocate nothing (a frame allocates nothing): every kernel the
// engine runs, at the engine's shapes, at 1 and 2 threads, counted after one warm-up pass.
//
// This binary replaces the global operator new and delete with counting ones, so it is separate
// from the other kernel tests. Every form is replaced (plain, array, nothrow, aligned, sized), and
// all of them allocate with malloc / aligned_alloc and free with free, so a replaced new is never
// paired with the runtime's delete or the other way round (AddressSanitizer's
// alloc-dealloc-mismatch). OpenMP's runtime allocates its thread teams with malloc, outside what
// this counts (kernels/parallel.hpp keeps a stream's team size fixed so that it does not).
#include <catch2/catch.hpp>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <new>
#include <utility>
#include <vector>

#include "kernels/ball_query.hpp"
#include "kernels/dense.hpp"
#include "kernels/fps.hpp"
#include "kernels/gather.hpp"
#include "kernels/knn.hpp"
#include "kernels/quaternion.hpp"
#include "kernels/reduce.hpp"
#include "test_util.hpp"

namespace {

std::atomic<long> g_allocations{0};

void* counted(std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(size == 0 ? 1 : size);
}

void* counted_aligned(std::size_t size, std::align_val_t align) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  const auto a = static_cast<std::size_t>(align);
  const std::size_t rounded = (size + a - 1) / a * a;  // aligned_alloc wants a multiple of a
  return std::aligned_alloc(a, rounded == 0 ? a : rounded);
}

void* or_throw(void* p) {
  if (p == nullptr) throw std::bad_alloc();
  return p;
}

}  // namespace

void* operator new(std::size_t size) { return or_throw(counted(size)); }
void* operator new[](std::size_t size) { return or_throw(counted(size)); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return counted(size); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return counted(size); }
void* operator new(std::size_t size, std::align_val_t a) {
  return or_throw(counted_aligned(size, a));
}
void* operator new[](std::size_t size, std::align_val_t a) {
  return or_throw(counted_aligned(size, a));
}
void* operator new(std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_aligned(size, a);
}
void* operator new[](std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_aligned(size, a);
}

void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }

namespace k = dslo::kernels;

namespace {

std::size_t u(int v) { return static_cast<std::size_t>(v); }

// Random weights of an MLP (in, w0, w1, ...), owned.
// With W^T as weight_t, as the network binds it: a libxsmm build runs libxsmm's product here.
struct Weights {
  std::vector<std::vector<float>> w, b, wt;
  k::Mlp mlp;
  Weights(const std::vector<int>& widths, std::uint32_t seed) {
    for (std::size_t l = 1; l < widths.size(); ++l) {
      w.push_back(k::test::random_values(u(widths[l]) * u(widths[l - 1]),
                                         seed + static_cast<std::uint32_t>(l), 0.1f));
      b.push_back(
          k::test::random_values(u(widths[l]), seed + 100u + static_cast<std::uint32_t>(l), 0.1f));
      wt.push_back(k::test::transposed(w.back(), widths[l], widths[l - 1]));
    }
    mlp.depth = static_cast<int>(w.size());
    for (std::size_t l = 0; l < w.size(); ++l)
      mlp.layer[l] = {w[l].data(), b[l].data(), widths[l + 1], widths[l], 0, wt[l].data()};
  }
};

long allocations_of(const std::function<void()>& f) {
  const long before = g_allocations.load();
  f();
  return g_allocations.load() - before;
}

}  // namespace

TEST_CASE("the counting operator new counts every form, and the references allocate") {
  CHECK(allocations_of([] { delete new int(1); }) == 1);
  CHECK(allocations_of([] { delete[] new float[7]; }) == 1);
  CHECK(allocations_of([] { delete new (std::nothrow) int(2); }) == 1);
  CHECK(allocations_of([] { delete[] new (std::nothrow) float[3]; }) == 1);
  struct alignas(64) Wide {
    float v[16];
  };
  std::uintptr_t address = 0;
  CHECK(allocations_of([&] {
          Wide* p = new Wide();
          address = reinterpret_cast<std::uintptr_t>(p);
          delete p;
        }) == 1);
  CHECK(address % 64 == 0);
  CHECK(allocations_of([] { delete[] new Wide[3]; }) == 1);
  CHECK(allocations_of([] { delete new (std::nothrow) Wide(); }) == 1);
  CHECK(allocations_of([] { delete[] new (std::nothrow) Wide[2]; }) == 1);
  CHECK(allocations_of([&] {
          void* p = ::operator new(100, std::align_val_t(128));
          address = reinterpret_cast<std::uintptr_t>(p);
          ::operator delete(p, 100, std::align_val_t(128));
        }) == 1);
  CHECK(address % 128 == 0);
  // The plain references allocate (documented): the counter sees it.
  const auto xyz = k::test::random_points(100, 1u);
  std::vector<k::Index> idx(10 * 4);
  CHECK(allocations_of([&] {
          k::knn_reference(idx.data(), nullptr, xyz.data(), 10, xyz.data(), 100, 4);
        }) > 0);
  CHECK(allocations_of([&] {
          k::ball_query_reference(idx.data(), xyz.data(), 10, xyz.data(), 100, 1.f, 4);
        }) > 0);
}

TEST_CASE("kernels allocate nothing in steady state, at 1 and 2 threads") {
  // Shapes of the default model (docs/layer_graph.md): 8192 points, level 0 of 2048 centroids
  // with k = 32, refinement cost volume k_q = 6 / k_s = 4, set upconv k = 8.
  const int n = 8192, m = 2048, kk = 32, kq = 6, C = 16;
  const auto xyz = k::test::scan_points(n, 1u);
  std::vector<float> fps_ws(k::fps_workspace_floats(n));
  std::vector<k::Index> picks(u(m)), groups(u(m) * u(kk)), nbr(u(m) * u(kq)), balls(u(m) * u(kk));
  std::vector<float> centres(3 * u(m));
  k::GridKnn scan_grid, level_grid;
  scan_grid.reserve(n);
  level_grid.reserve(m);
  k::BallQuery ball;
  ball.reserve(n);

  // Pyramid level 0 MLP [8, 8, 16] over [x_j - x_c, x_j]; the cost-volume embedding [128, 64, 64]
  // over [G (10), f (16), g (16)]; a mask [128, 64] over 144.
  const Weights pyramid({6, 8, 8, 16}, 10u), embed({10 + 2 * C, 128, 64, 64}, 20u),
      mask({144, 128, 64}, 30u);
  const auto f = k::test::random_values(u(m) * u(C), 40u);
  const auto mask_in = k::test::random_values(u(m) * 144, 41u);
  std::vector<float> pair_in(u(m) * u(kk) * 6), pair_out(u(m) * u(kk) * 16), level_feat(u(m) * 16);
  std::vector<float> geo(u(m) * u(kq) * 10), h(u(m) * u(kq) * 128), e(u(m) * u(kq) * 64),
      e_att(u(m) * 64);
  std::vector<float> cat(u(m) * u(kq) * (10 + 2 * C)), big_in(u(m) * 256), big_out(u(m) * 128);
  std::vector<float> mlp_ws(std::max({k::mlp_parallel_scratch_floats(embed.mlp, 2),
                                      k::mlp_parallel_scratch_floats(mask.mlp, 2),
                                      k::mlp_scratch_floats(pyramid.mlp, m * kk)}));
  std::vector<float> mask_out(u(m) * 64), pooled(64);
  // A 128 x 256 layer over 2048 rows: several kMaxProductFloats chunks per row block (Eigen's
  // product: no weight_t), and the same with weight_t (libxsmm's, in a libxsmm build).
  const auto wide_w = k::test::random_values(128u * 256u, 50u, 0.05f);
  const auto wide_wt = k::test::transposed(wide_w, 128, 256);
  const k::Dense wide{wide_w.data(), nullptr, 128, 256, 0};
  const k::Dense wide_t{wide_w.data(), nullptr, 128, 256, 0, wide_wt.data()};
  k::Pose pose;
  pose.q = k::quat_normalize({0.9f, 0.1f, -0.2f, 0.05f});
  pose.t[0] = 0.3f;

  int threads = 1;
  // Each step of a frame-like sequence, named, so a failure says which kernel allocated.
  const std::vector<std::pair<const char*, std::function<void()>>> steps = {
      {"fps 8192 -> 2048", [&] { k::fps(picks.data(), xyz.data(), n, m, fps_ws.data(), threads); }},
      {"gather_rows (centroid xyz)",
       [&] { k::gather_rows(centres.data(), 3, xyz.data(), 3, picks.data(), m); }},
      {"GridKnn set_points (8192)", [&] { scan_grid.set_points(xyz.data(), n); }},
      {"GridKnn search (2048 x 32)",
       [&] { scan_grid.search(groups.data(), centres.data(), m, kk, threads); }},
      {"GridKnn set_points (2048)", [&] { level_grid.set_points(centres.data(), m); }},
      {"GridKnn search (2048 x 6)",
       [&] { level_grid.search(nbr.data(), centres.data(), m, kq, threads); }},
      {"BallQuery set_points", [&] { ball.set_points(xyz.data(), n); }},
      {"BallQuery search (r = 1 m, k = 32)",
       [&] { ball.search(balls.data(), centres.data(), m, 1.f, kk, threads); }},
      {"relative_xyz",
       [&] {
         k::relative_xyz(pair_in.data(), 6, xyz.data(), groups.data(), centres.data(), m, kk);
       }},
      {"gather_rows (strided)",
       [&] { k::gather_rows(pair_in.data() + 3, 6, xyz.data(), 3, groups.data(), m * kk); }},
      {"mlp (serial, 65536 rows)",
       [&] {
         k::mlp(pair_out.data(), 16, pair_in.data(), 6, m * kk, pyramid.mlp, k::Activation::kRelu,
                mlp_ws.data());
       }},
      {"max_over_neighbours",
       [&] { k::max_over_neighbours(level_feat.data(), 16, pair_out.data(), 16, m, kk, 16); }},
      {"pair_geometry",
       [&] { k::pair_geometry(geo.data(), centres.data(), centres.data(), nbr.data(), m, kq); }},
      {"copy_rows", [&] { k::copy_rows(cat.data(), 10 + 2 * C, geo.data(), 10, m * kq, 10); }},
      {"mlp_parallel (embed)",
       [&] {
         k::mlp_parallel(e.data(), 64, cat.data(), 10 + 2 * C, m * kq, embed.mlp,
                         k::Activation::kRelu, mlp_ws.data(), threads);
       }},
      {"dense_parallel (split part)",
       [&] {
         k::dense_parallel(h.data(), 128, f.data(), C, m, embed.mlp.layer[0].columns(10, C),
                           k::Activation::kNone, false, threads);
       }},
      {"dense_parallel (accumulate)",
       [&] {
         k::dense_parallel(h.data(), 128, geo.data(), 10, m * kq, embed.mlp.layer[0].columns(0, 10),
                           k::Activation::kRelu, true, threads);
       }},
      {"dense (serial)",
       [&] {
         k::dense(e.data(), 64, h.data(), 128, m * kq, embed.mlp.layer[1], k::Activation::kRelu);
       }},
      {"linear (several chunks)",
       [&] { k::linear(big_out.data(), 128, big_in.data(), 256, m, wide, false); }},
      {"dense_parallel (128 x 256)",
       [&] {
         k::dense_parallel(big_out.data(), 128, big_in.data(), 256, m, wide, k::Activation::kRelu,
                           false, threads);
       }},
      {"dense_parallel (128 x 256, weight_t)",
       [&] {
         k::dense_parallel(big_out.data(), 128, big_in.data(), 256, m, wide_t, k::Activation::kRelu,
                           false, threads);
       }},
      {"mlp_parallel (mask)",
       [&] {
         k::mlp_parallel(mask_out.data(), 64, mask_in.data(), 144, m, mask.mlp,
                         k::Activation::kRelu, mlp_ws.data(), threads);
       }},
      {"softmax_weighted_sum (per pair)",
       [&] {
         k::softmax_weighted_sum(e_att.data(), 64, e.data(), 64, e.data(), 64, nullptr, m, kq, 64);
       }},
      {"softmax_weighted_sum (gathered)",
       [&] {
         k::softmax_weighted_sum(e_att.data(), 64, e.data(), 64, mask_out.data(), 64, nbr.data(), m,
                                 kq, 64);
       }},
      {"softmax_points_weighted_sum",
       [&] {
         k::softmax_points_weighted_sum(pooled.data(), mask_out.data(), e_att.data(), m, 64);
       }},
      {"warp_points", [&] { k::warp_points(centres.data(), centres.data(), m, pose); }},
      {"compose_pose", [&] { pose = k::compose_pose(pose, pose); }},
  };
  for (const int t : {1, 2}) {
    threads = t;
    for (const auto& step : steps) step.second();  // warm-up: buffers reach their sizes
    for (const auto& step : steps) {
      const long allocations = allocations_of(step.second);  // before INFO, which allocates
      INFO(step.first << " at " << t << " thread(s)");
      CHECK(allocations == 0);
    }
  }
}

TEST_CASE("GridKnn and BallQuery allocate nothing after reserve, even on the first set") {
  const auto xyz = k::test::scan_points(4096, 2u);
  const auto q = k::test::scan_points(512, 3u);
  std::vector<k::Index> idx(512 * 16);
  k::GridKnn grid;
  k::BallQuery ball;
  grid.reserve(4096);
  ball.reserve(4096);
  for (const int n : {4096, 1000, 4096}) {
    INFO("n " << n);
    CHECK(allocations_of([&] { grid.set_points(xyz.data(), n); }) == 0);
    CHECK(allocations_of([&] { grid.search(idx.data(), q.data(), 512, 16, 2); }) == 0);
    CHECK(allocations_of([&] { ball.set_points(xyz.data(), n); }) == 0);
    CHECK(allocations_of([&] { ball.search(idx.data(), q.data(), 512, 2.f, 16, 2); }) == 0);
  }
  // A set larger than reserved allocates once, then never again at that size.
  const auto more = k::test::scan_points(6000, 4u);
  CHECK(allocations_of([&] { grid.set_points(more.data(), 6000); }) > 0);
  CHECK(allocations_of([&] { grid.set_points(more.data(), 6000); }) == 0);
}
