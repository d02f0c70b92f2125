// Micro-benchmarks of the hand-written kernels at the shapes the DSLO engine runs
// (network.md, default model config of docs/layer_graph.md).
//
//   dslo_kernel_bench                 every case at 1 and 2 threads (~1 minute)
//   dslo_kernel_bench --threads N     only at N threads
//   dslo_kernel_bench --quick         fewer repetitions and a shorter crossover sweep
//   dslo_kernel_bench --budget S      seconds of timed runs per case (default 0.3)
//
// Each case: two warm-up runs (not timed), then repeated timed runs until the budget is spent
// (at least 5, at most 40); prints the wall-clock median, p90 and minimum and the median
// process CPU time (all threads) in milliseconds. On a shared machine a CPU time well below the
// wall time means the kernel was waiting for a core, not computing; the minimum is then the
// better estimate of the uncontended time.
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <functional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "kernels/fps.hpp"
#include "kernels/gather.hpp"
#include "kernels/knn.hpp"
#include "kernels/mlp.hpp"
#include "kernels/reduce.hpp"
#if defined(DSLO_BENCH_HAVE_GRID_KNN)
#include "kernels/layers/grid_knn.hpp"
#endif

namespace k = dslo::kernels;

namespace {

struct Options {
  std::vector<int> threads = {1, 2};
  double budget_s = 0.3;
  bool quick = false;
};

struct Timing {
  double min_ms = 0.0, median_ms = 0.0, p90_ms = 0.0;  // wall clock
  double cpu_median_ms = 0.0;            // process CPU time (all threads): shows a loaded machine
  int reps = 0;
};

double cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
}

Timing measure(const std::function<void()>& run, double budget_s) {
  using clock = std::chrono::steady_clock;
  run();
  run();  // warm-up: caches, page faults, OpenMP thread pool
  std::vector<double> ms, cpu;
  const auto start = clock::now();
  while (ms.size() < 5 ||
         (ms.size() < 40 && std::chrono::duration<double>(clock::now() - start).count() < budget_s)) {
    const double c0 = cpu_ms();
    const auto t0 = clock::now();
    run();
    ms.push_back(std::chrono::duration<double, std::milli>(clock::now() - t0).count());
    cpu.push_back(cpu_ms() - c0);
  }
  std::sort(ms.begin(), ms.end());
  std::sort(cpu.begin(), cpu.end());
  Timing t;
  t.reps = static_cast<int>(ms.size());
  t.min_ms = ms.front();
  t.median_ms = ms[ms.size() / 2];
  t.cpu_median_ms = cpu[cpu.size() / 2];
  t.p90_ms = ms[std::min(ms.size() - 1, static_cast<std::size_t>(0.9 * static_cast<double>(ms.size())))];
  return t;
}

void report(const std::string& name, int threads, const Timing& t) {
  std::printf("  %-62s %2d %9.3f %9.3f %9.3f %9.3f %4d\n", name.c_str(), threads, t.median_ms,
              t.p90_ms, t.min_ms, t.cpu_median_ms, t.reps);
  std::fflush(stdout);
}

std::vector<float> uniform_points(int n, unsigned seed) {
  // A LiDAR-like box: 60 m x 3 m x 60 m (the default crop), uniform.
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> xz(-30.f, 30.f), y(-2.f, 1.1f);
  std::vector<float> p(3 * static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    p[3 * i] = xz(rng);
    p[3 * i + 1] = y(rng);
    p[3 * i + 2] = xz(rng);
  }
  return p;
}

std::vector<float> normal_values(std::size_t count, unsigned seed, float scale) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.f, scale);
  std::vector<float> v(count);
  for (auto& x : v) x = g(rng);
  return v;
}

void bench_fps(const Options& o, int threads) {
  const auto xyz = uniform_points(8192, 1u);
  std::vector<float> ws(k::fps_workspace_floats(8192));
  std::vector<k::Index> out(2048);
  report("fps 8192 -> 2048", threads,
         measure([&] { k::fps(out.data(), xyz.data(), 8192, 2048, ws.data(), threads); }, o.budget_s));
}

// One kNN shape: brute force; our KD tree and FLANN's, each as search alone (tree prebuilt) and
// as build + search (the per-frame cost when a set is searched once); the auto choice.
void bench_knn_shape(const Options& o, int threads, int m, int n, int kk, const char* label) {
  const auto pts = uniform_points(n, 2u);
  const auto q = m == n ? pts : uniform_points(m, 3u);
  std::vector<k::Index> idx(static_cast<std::size_t>(m) * kk);
  k::KnnIndex built;
  built.set_points(pts.data(), n, true);
  built.build_flann_tree();
  k::KnnIndex fresh;
  fresh.reserve(n);
  char name[128];
  auto line = [&](const char* what, const std::function<void()>& run) {
    std::snprintf(name, sizeof name, "knn %s %s", label, what);
    report(name, threads, measure(run, o.budget_s));
  };
  line("brute force", [&] { built.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kBruteForce); });
  line("KD tree (search)", [&] { built.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kKdTree); });
  line("KD tree (build + search)", [&] {
    fresh.set_points(pts.data(), n, true);
    fresh.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kKdTree);
  });
  line("FLANN (search)", [&] { built.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kFlann); });
  line("FLANN (build + search)", [&] {
    fresh.set_points(pts.data(), n, false);
    fresh.build_flann_tree();
    fresh.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kFlann);
  });
#if defined(DSLO_BENCH_HAVE_GRID_KNN)
  dslo::layers::GridKnn grid;  // the engine's exact grid kNN (kernels/layers), as a competitor
  grid.reserve(n);
  line("layers::GridKnn (build + search)", [&] {
    grid.set_points(pts.data(), n);
    grid.search(idx.data(), q.data(), m, kk, threads);
  });
#endif
  line("ball query (r = 2 m)", [&] { built.ball_query(idx.data(), q.data(), m, 2.f, kk, threads); });
  const bool use_tree = k::choose_knn_backend(m, n, kk) == k::KnnBackend::kKdTree;
  line(use_tree ? "auto = KD tree (build + search)" : "auto = brute force", [&] {
    fresh.set_points(pts.data(), n, use_tree);
    fresh.search(idx.data(), nullptr, q.data(), m, kk, threads);
  });
}

// Level-0 refinement cost volume embedding: 2048 queries, k = 6, input [G_ij (10), f_i (16),
// g_j (16)] = 42, MLP [128, 64, 64], then the max over the 6 neighbours (as a consumer would).
void bench_grouping_mlp(const Options& o, int threads) {
  const int m = 2048, n = 2048, kk = 6, C = 16;
  const auto p = uniform_points(m, 4u), qxyz = uniform_points(n, 5u);
  k::KnnIndex index;
  index.set_points(qxyz.data(), n, false);
  std::vector<k::Index> idx(static_cast<std::size_t>(m) * kk);
  index.search(idx.data(), nullptr, p.data(), m, kk, 1);
  const auto f = normal_values(static_cast<std::size_t>(m) * C, 6u, 1.f);
  const auto g = normal_values(static_cast<std::size_t>(n) * C, 7u, 1.f);
  const std::vector<int> widths = {42, 128, 64, 64};
  std::vector<std::vector<float>> w, b;
  std::vector<k::DenseLayer> layers;
  for (std::size_t l = 1; l < widths.size(); ++l) {
    w.push_back(normal_values(static_cast<std::size_t>(widths[l]) * widths[l - 1], 8u + static_cast<unsigned>(l), 0.1f));
    b.push_back(normal_values(static_cast<std::size_t>(widths[l]), 20u + static_cast<unsigned>(l), 0.1f));
  }
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) layers.push_back({w[l].data(), b[l].data(), widths[l + 1], widths[l]});
  std::vector<float> geo(static_cast<std::size_t>(m) * kk * 10), concat(static_cast<std::size_t>(m) * kk * 42);
  std::vector<float> out(static_cast<std::size_t>(m) * kk * 64), pooled(static_cast<std::size_t>(m) * 64);
  const k::InputPart parts[] = {{k::PartSource::kPerPair, geo.data(), 10, 0, 0},
                                {k::PartSource::kPerQuery, f.data(), C, 10, 0},
                                {k::PartSource::kPerNeighbour, g.data(), C, 26, 0}};
  std::vector<float> ws_concat(k::mlp_workspace_floats(layers.data(), 3, threads));
  std::vector<float> ws_split(k::pair_mlp_workspace_floats(parts, 3, m, n, layers.data(), 3, threads));
  report("group+MLP L0 CV (2048x6, 42->128-64-64) concat + mlp_forward", threads, measure([&] {
           k::pair_geometry(geo.data(), p.data(), qxyz.data(), idx.data(), m, kk);
           k::concat_pair_input(concat.data(), 42, parts, 3, idx.data(), m, kk, threads);
           k::mlp_forward(out.data(), concat.data(), 0, m * kk, layers.data(), 3, k::LastActivation::kRelu, ws_concat.data(), threads);
           k::max_over_neighbours(pooled.data(), out.data(), m, kk, 64, threads);
         }, o.budget_s));
  report("group+MLP L0 CV (2048x6, 42->128-64-64) split pair_mlp", threads, measure([&] {
           k::pair_geometry(geo.data(), p.data(), qxyz.data(), idx.data(), m, kk);
           k::pair_mlp_forward(out.data(), parts, 3, idx.data(), m, kk, n, layers.data(), 3, k::LastActivation::kRelu, ws_split.data(), threads);
           k::max_over_neighbours(pooled.data(), out.data(), m, kk, 64, threads);
         }, o.budget_s));
}

// Level-0 set abstraction of the pyramid end to end (network.md "Point feature pyramid"): FPS
// 8192 -> 2048, kNN k = 32 of the centroids in the 8192 points (auto backend, tree built),
// pair input [x_j - x_c (3, per pair), x_j (3, per neighbour point)], MLP [8, 8, 16], max over j.
void bench_pyramid_l0(const Options& o, int threads) {
  const int n = 8192, m = 2048, kk = 32;
  const auto xyz = uniform_points(n, 50u);
  std::vector<float> fps_ws(k::fps_workspace_floats(n)), centres(3 * static_cast<std::size_t>(m));
  std::vector<k::Index> picks(static_cast<std::size_t>(m)), idx(static_cast<std::size_t>(m) * kk);
  std::vector<float> rel(idx.size() * 3), pairs(idx.size() * 16), features(static_cast<std::size_t>(m) * 16);
  const std::vector<int> widths = {6, 8, 8, 16};
  std::vector<std::vector<float>> w, b;
  std::vector<k::DenseLayer> layers;
  for (std::size_t l = 1; l < widths.size(); ++l) {
    w.push_back(normal_values(static_cast<std::size_t>(widths[l]) * widths[l - 1], 60u + static_cast<unsigned>(l), 0.3f));
    b.push_back(normal_values(static_cast<std::size_t>(widths[l]), 70u + static_cast<unsigned>(l), 0.1f));
  }
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) layers.push_back({w[l].data(), b[l].data(), widths[l + 1], widths[l]});
  const k::InputPart parts[] = {{k::PartSource::kPerPair, rel.data(), 3, 0, 0},
                                {k::PartSource::kPerNeighbour, xyz.data(), 3, 3, 0}};
  std::vector<float> ws(k::pair_mlp_workspace_floats(parts, 2, m, n, layers.data(), 3, threads));
  k::KnnIndex index;
  index.reserve(n);
  const bool tree = k::choose_knn_backend(m, n, kk) == k::KnnBackend::kKdTree;
  report("pyramid L0: FPS + kNN(32) + [8,8,16] split MLP + max", threads, measure([&] {
           k::fps(picks.data(), xyz.data(), n, m, fps_ws.data(), threads);
           for (int i = 0; i < m; ++i)
             for (int c = 0; c < 3; ++c) centres[3 * i + c] = xyz[3 * static_cast<std::size_t>(picks[i]) + c];
           index.set_points(xyz.data(), n, tree);
           index.search(idx.data(), nullptr, centres.data(), m, kk, threads);
           k::relative_xyz(rel.data(), xyz.data(), idx.data(), centres.data(), m, kk);
           k::pair_mlp_forward(pairs.data(), parts, 2, idx.data(), m, kk, n, layers.data(), 3,
                               k::LastActivation::kRelu, ws.data(), threads);
           k::max_over_neighbours(features.data(), pairs.data(), m, kk, 16, threads);
         }, o.budget_s));
  report("pyramid L0: of which [8,8,16] split MLP + max", threads, measure([&] {
           k::pair_mlp_forward(pairs.data(), parts, 2, idx.data(), m, kk, n, layers.data(), 3,
                               k::LastActivation::kRelu, ws.data(), threads);
           k::max_over_neighbours(features.data(), pairs.data(), m, kk, 16, threads);
         }, o.budget_s));
}

// Brute force vs the KD trees (build included: the cost of a set searched once) over a sweep.
void bench_crossover(const Options& o, int threads) {
  const std::vector<int> sizes = o.quick ? std::vector<int>{256, 1024, 4096, 8192}
                                         : std::vector<int>{128, 256, 512, 1024, 2048, 4096, 8192, 16384};
  std::printf("  %-6s %-5s %-3s %9s %9s %9s %9s  %s\n", "n", "m", "k", "brute", "kd+build", "kd", "flann+b",
              "faster (brute vs kd+build) / auto");
  for (const int kk : {6, 32}) {
    for (const int n : sizes) {
      for (const int m : {64, 2048}) {
        if (kk > n) continue;
        const auto pts = uniform_points(n, 30u + static_cast<unsigned>(n));
        const auto q = uniform_points(m, 40u + static_cast<unsigned>(m));
        std::vector<k::Index> idx(static_cast<std::size_t>(m) * kk);
        k::KnnIndex index, fresh;
        index.set_points(pts.data(), n, true);
        fresh.reserve(n);
        const double budget = o.budget_s / 3;
        const Timing brute = measure([&] { index.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kBruteForce); }, budget);
        const Timing kd = measure([&] { index.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kKdTree); }, budget);
        const Timing kd_build = measure([&] {
          fresh.set_points(pts.data(), n, true);
          fresh.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kKdTree);
        }, budget);
        const Timing flann_build = measure([&] {
          fresh.set_points(pts.data(), n, false);
          fresh.build_flann_tree();
          fresh.search(idx.data(), nullptr, q.data(), m, kk, threads, k::KnnBackend::kFlann);
        }, budget);
        const bool auto_kd = k::choose_knn_backend(m, n, kk) == k::KnnBackend::kKdTree;
        std::printf("  %-6d %-5d %-3d %9.3f %9.3f %9.3f %9.3f  %s / %s\n", n, m, kk, brute.median_ms,
                    kd_build.median_ms, kd.median_ms, flann_build.median_ms,
                    kd_build.median_ms < brute.median_ms ? "kd" : "brute", auto_kd ? "kd" : "brute");
        std::fflush(stdout);
      }
    }
  }
}

Options parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc) {
      o.threads = {std::max(1, std::atoi(argv[++i]))};
    } else if (a == "--budget" && i + 1 < argc) {
      o.budget_s = std::max(0.0, std::atof(argv[++i]));
    } else if (a == "--quick") {
      o.quick = true;
      o.budget_s = 0.1;
    } else {
      std::fprintf(stderr, "usage: dslo_kernel_bench [--threads N] [--budget SECONDS] [--quick]\n");
      std::exit(a == "--help" || a == "-h" ? 0 : 2);
    }
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse(argc, argv);
  std::printf("dslo_kernel_bench\n");
  std::printf("  compiler: %s; -march=native: %s (DSLO_NATIVE_BUILD=%d)\n", __VERSION__,
              DSLO_NATIVE_BUILD ? "yes" : "no", DSLO_NATIVE_BUILD ? 1 : 0);
  std::printf("  Eigen %d.%d.%d; hardware threads: %u; omp_get_max_threads: %d; SIMD: %s\n",
              EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION, EIGEN_MINOR_VERSION,
              std::thread::hardware_concurrency(), omp_get_max_threads(), Eigen::SimdInstructionSetsInUse());
  std::printf("  timing: 2 warm-up runs, then >= 5 runs for %.2f s per case; milliseconds\n\n", o.budget_s);
  for (const int t : o.threads) {
    std::printf("== %d thread%s ==\n", t, t == 1 ? "" : "s");
    std::printf("  %-62s %2s %9s %9s %9s %9s %4s\n", "case", "th", "median", "p90", "min", "cpu med",
                "reps");
    bench_fps(o, t);
    bench_knn_shape(o, t, 2048, 2048, 6, "2048 in 2048, k=6");
    bench_knn_shape(o, t, 2048, 1024, 8, "2048 in 1024, k=8");
    bench_knn_shape(o, t, 2048, 8192, 32, "2048 in 8192, k=32");
    bench_grouping_mlp(o, t);
    bench_pyramid_l0(o, t);
    std::printf("  kNN crossover (medians, %d thread%s):\n", t, t == 1 ? "" : "s");
    bench_crossover(o, t);
    std::printf("\n");
  }
  return 0;
}
