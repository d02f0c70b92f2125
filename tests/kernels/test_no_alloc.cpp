// Steady-state kernel calls allocate nothing (style anchor 4: a frame allocates nothing).
// This binary replaces the global operator new with a counting one, so it is separate from the
// other kernel tests. OpenMP's own thread pool uses malloc and is outside what this counts.
#include <catch2/catch.hpp>

#include <atomic>
#include <cstdlib>
#include <functional>
#include <utility>
#include <new>
#include <vector>

#include "kernels/fps.hpp"
#include "kernels/gather.hpp"
#include "kernels/knn.hpp"
#include "kernels/mlp.hpp"
#include "kernels/quaternion.hpp"
#include "kernels/reduce.hpp"
#include "test_util.hpp"

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

void* operator new(std::size_t size) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace k = dslo::kernels;

TEST_CASE("kernels allocate nothing in steady state, at 1 and 2 threads") {
  const int n = 8192, m = 2048, kk = 32;
  const auto xyz = k::test::random_points(n, 1u);
  std::vector<float> fps_ws(k::fps_workspace_floats(n));
  std::vector<k::Index> centres(m), nbr(static_cast<std::size_t>(m) * kk);
  std::vector<float> centre_xyz(3 * static_cast<std::size_t>(m)), d2(nbr.size());
  k::KnnIndex index;
  index.reserve(n);

  // MLP [128, 64, 64] over [x_j - x_c (3, per pair), f_j (16, per neighbour), f_i (16, per query)].
  const std::vector<int> widths = {35, 128, 64, 64};
  std::vector<std::vector<float>> w, b;
  std::vector<k::DenseLayer> layers;
  for (std::size_t l = 1; l < widths.size(); ++l) {
    w.push_back(k::test::random_values(static_cast<std::size_t>(widths[l]) * widths[l - 1], 10u + l, 0.1f));
    b.push_back(k::test::random_values(static_cast<std::size_t>(widths[l]), 20u + l, 0.1f));
  }
  for (std::size_t l = 0; l < w.size(); ++l) layers.push_back({w[l].data(), b[l].data(), widths[l + 1], widths[l]});
  const auto f = k::test::random_values(static_cast<std::size_t>(n) * 16, 30u);
  std::vector<float> rel(nbr.size() * 3), pair_out(nbr.size() * 64), pooled(static_cast<std::size_t>(m) * 64);
  std::vector<float> geo(nbr.size() * 10), concat(nbr.size() * 35), gathered(nbr.size() * 16), pose_out(64);
  const k::InputPart parts[] = {{k::PartSource::kPerPair, rel.data(), 3, 0, 0},
                                {k::PartSource::kPerNeighbour, f.data(), 16, 3, 0},
                                {k::PartSource::kPerQuery, f.data(), 16, 19, 0}};
  std::vector<float> mlp_ws(std::max(k::pair_mlp_workspace_floats(parts, 3, m, n, layers.data(), 3, 2),
                                     k::mlp_workspace_floats(layers.data(), 3, 2)));
  k::Pose pose;
  pose.q = k::quat_normalize({0.9f, 0.1f, -0.2f, 0.05f});

  // Each step of a frame-like sequence, named, so a failure says which kernel allocated.
  int threads = 1;
  const std::vector<std::pair<const char*, std::function<void()>>> steps = {
      {"fps", [&] { k::fps(centres.data(), xyz.data(), n, m, fps_ws.data(), threads); }},
      {"gather centres", [&] {
         for (int i = 0; i < m; ++i)
           for (int c = 0; c < 3; ++c) centre_xyz[3 * i + c] = xyz[3 * static_cast<std::size_t>(centres[i]) + c];
       }},
      {"set_points + KD tree", [&] { index.set_points(xyz.data(), n, true); }},
      {"knn KD tree", [&] { index.search(nbr.data(), d2.data(), centre_xyz.data(), m, kk, threads, k::KnnBackend::kKdTree); }},
      {"knn brute force", [&] { index.search(nbr.data(), d2.data(), centre_xyz.data(), m, kk, threads, k::KnnBackend::kBruteForce); }},
      {"knn auto", [&] { index.search(nbr.data(), nullptr, centre_xyz.data(), m, kk, threads); }},
      {"ball query", [&] { index.ball_query(nbr.data(), centre_xyz.data(), m, 1.5f, kk, threads); }},
      {"relative_xyz", [&] { k::relative_xyz(rel.data(), xyz.data(), nbr.data(), centre_xyz.data(), m, kk); }},
      {"pair_geometry", [&] { k::pair_geometry(geo.data(), centre_xyz.data(), xyz.data(), nbr.data(), m, kk); }},
      {"gather_rows", [&] { k::gather_rows(gathered.data(), f.data(), 16, nbr.data(), m * kk, threads); }},
      {"concat_pair_input", [&] { k::concat_pair_input(concat.data(), 35, parts, 3, nbr.data(), m, kk, threads); }},
      {"mlp_forward", [&] {
         k::mlp_forward(pair_out.data(), concat.data(), 0, m * kk, layers.data(), 3, k::LastActivation::kRelu, mlp_ws.data(), threads);
       }},
      {"pair_mlp_forward", [&] {
         k::pair_mlp_forward(pair_out.data(), parts, 3, nbr.data(), m, kk, n, layers.data(), 3, k::LastActivation::kRelu, mlp_ws.data(), threads);
       }},
      {"max_over_neighbours", [&] { k::max_over_neighbours(pooled.data(), pair_out.data(), m, kk, 64, threads); }},
      {"softmax_weighted_sum", [&] { k::softmax_weighted_sum(pooled.data(), pair_out.data(), pair_out.data(), m, kk, 64, threads); }},
      {"softmax_weighted_sum_gathered", [&] {
         k::softmax_weighted_sum_gathered(pooled.data(), pair_out.data(), f.data(), nbr.data(), m, kk, 16, threads);
       }},
      {"softmax_points_weighted_sum", [&] { k::softmax_points_weighted_sum(pose_out.data(), pooled.data(), pooled.data(), m, 64); }},
      {"warp_points", [&] { k::warp_points(centre_xyz.data(), centre_xyz.data(), m, pose); }},
      {"compose_pose", [&] { pose = k::compose_pose(pose, pose); }},
  };
  for (const int t : {1, 2}) {
    threads = t;
    for (const auto& step : steps) step.second();  // warm-up: buffers reach their sizes
    for (const auto& step : steps) {
      const long before = g_allocations.load();
      step.second();
      const long allocations = g_allocations.load() - before;  // before INFO, which allocates
      INFO(step.first << " at " << t << " thread(s)");
      CHECK(allocations == 0);
    }
  }
  // And the counter does count: the FLANN backend allocates per search.
  index.build_flann_tree();
  const long before = g_allocations.load();
  index.search(nbr.data(), nullptr, centre_xyz.data(), 16, kk, 1, k::KnnBackend::kFlann);
  const long flann_allocations = g_allocations.load() - before;
  CHECK(flann_allocations > 0);
}
