// Micro-benchmarks of the kernels the DSLO engine runs, at the shapes it runs them (network.md,
// default model config of docs/layer_graph.md: 8192 points, levels 2048 / 1024 / 256 / 64 with
// k 32 / 32 / 16 / 16, refinement cost volume k_q = 6 / k_s = 4, coarse cost volume at level 2
// with k_q = 32, coarse set abstraction k = 16, set upconv k = 8). The plain references run as
// baselines where they are cheap enough to time.
//
//   dslo_kernel_bench                 every case at 1 and 2 threads (~1 minute)
//   dslo_kernel_bench --threads N     only at N threads
//   dslo_kernel_bench --quick         fewer repetitions, no slow reference baselines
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

#include "kernels/ball_query.hpp"
#include "kernels/dense.hpp"
#include "kernels/fps.hpp"
#include "kernels/gather.hpp"
#include "kernels/knn.hpp"
#include "kernels/narrow_mlp.hpp"
#include "kernels/reduce.hpp"

namespace k = dslo::kernels;

namespace {

struct Options {
  std::vector<int> threads = {1, 2};
  double budget_s = 0.3;
  bool quick = false;
};

struct Timing {
  double min_ms = 0.0, median_ms = 0.0, p90_ms = 0.0;  // wall clock
  double cpu_median_ms = 0.0;  // process CPU time (all threads): shows a loaded machine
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
  while (
      ms.size() < 5 ||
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
  t.p90_ms =
      ms[std::min(ms.size() - 1, static_cast<std::size_t>(0.9 * static_cast<double>(ms.size())))];
  return t;
}

void report(const std::string& name, int threads, const Timing& t) {
  std::printf("  %-62s %2d %9.3f %9.3f %9.3f %9.3f %4d\n", name.c_str(), threads, t.median_ms,
              t.p90_ms, t.min_ms, t.cpu_median_ms, t.reps);
  std::fflush(stdout);
}

void line(const Options& o, int threads, const std::string& name,
          const std::function<void()>& run) {
  report(name, threads, measure(run, o.budget_s));
}

std::size_t u(int v) { return static_cast<std::size_t>(v); }

std::vector<float> uniform_points(int n, unsigned seed) {
  // A LiDAR-like box: 60 m x 3 m x 60 m (the default crop), uniform.
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> xz(-30.f, 30.f), y(-2.f, 1.1f);
  std::vector<float> p(3 * u(n));
  for (std::size_t i = 0; i < u(n); ++i) {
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

// The FPS sample of a set: its first m picks, as the engine's pyramid levels are.
std::vector<float> fps_sample(const std::vector<float>& xyz, int m) {
  const int n = static_cast<int>(xyz.size() / 3);
  std::vector<float> ws(k::fps_workspace_floats(n)), out(3 * u(m));
  std::vector<k::Index> idx(u(m));
  k::fps(idx.data(), xyz.data(), n, m, ws.data(), 1);
  k::gather_rows(out.data(), 3, xyz.data(), 3, idx.data(), m);
  return out;
}

// Random weights of an MLP (in, w0, w1, ...), owned.
// With W^T bound as the network binds it (src/network/weights.cpp), so that the products are
// the engine's own (libxsmm's in a libxsmm build; before 2026-12-22 these cases ran Eigen's).
struct Weights {
  std::vector<std::vector<float>> w, b, wt;
  k::Mlp mlp;
  Weights(const std::vector<int>& widths, unsigned seed) {
    for (std::size_t l = 1; l < widths.size(); ++l) {
      const int out = widths[l], in = widths[l - 1];
      w.push_back(normal_values(u(out) * u(in), seed + static_cast<unsigned>(l), 0.1f));
      b.push_back(normal_values(u(out), seed + 100u + static_cast<unsigned>(l), 0.1f));
      wt.emplace_back(u(out) * u(in));
      for (int o = 0; o < out; ++o)
        for (int i = 0; i < in; ++i)
          wt.back()[u(i) * u(out) + u(o)] = w.back()[u(o) * u(in) + u(i)];
    }
    mlp.depth = static_cast<int>(w.size());
    for (std::size_t l = 0; l < w.size(); ++l)
      mlp.layer[l] = {
          w[l].data(), b[l].data(), widths[l + 1],
          widths[l],   0,           k::product_uses_weight_t() ? wt[l].data() : nullptr};
  }
};

// The engine's point sets: the scan and its pyramid levels (FPS samples of one another).
struct Sets {
  std::vector<float> scan = uniform_points(8192, 1u);
  std::vector<float> l0 = fps_sample(scan, 2048);
  std::vector<float> l1 = fps_sample(l0, 1024);
  std::vector<float> l2 = fps_sample(l1, 256);
  std::vector<float> l3 = fps_sample(l2, 64);
};

void bench_fps(const Options& o, int threads, const Sets& s) {
  std::vector<float> ws(k::fps_workspace_floats(8192));
  std::vector<k::Index> out(2048);
  line(o, threads, "fps 8192 -> 2048",
       [&] { k::fps(out.data(), s.scan.data(), 8192, 2048, ws.data(), threads); });
  line(o, threads, "fps 2048 -> 1024",
       [&] { k::fps(out.data(), s.l0.data(), 2048, 1024, ws.data(), threads); });
  if (threads == 1)  // serial by definition
    line(o, threads, "fps_reference 8192 -> 2048 (baseline)",
         [&] { k::fps_reference(out.data(), s.scan.data(), 8192, 2048); });
}

// One kNN shape of the engine: GridKnn set_points alone ("build"), search alone, both (a set
// searched once per frame pays both), and knn_reference as a baseline when asked.
void bench_knn_shape(const Options& o, int threads, const std::vector<float>& queries,
                     const std::vector<float>& points, int kk, const char* label, bool reference) {
  const int m = static_cast<int>(queries.size() / 3), n = static_cast<int>(points.size() / 3);
  std::vector<k::Index> idx(u(m) * u(kk));
  k::GridKnn grid;
  grid.reserve(n);
  grid.set_points(points.data(), n);
  const std::string name = std::string("knn ") + label;
  line(o, threads, name + " build", [&] { grid.set_points(points.data(), n); });
  line(o, threads, name + " search",
       [&] { grid.search(idx.data(), queries.data(), m, kk, threads); });
  line(o, threads, name + " build+search", [&] {
    grid.set_points(points.data(), n);
    grid.search(idx.data(), queries.data(), m, kk, threads);
  });
  if (reference && threads == 1)
    line(o, threads, name + " knn_reference",
         [&] { k::knn_reference(idx.data(), nullptr, queries.data(), m, points.data(), n, kk); });
}

void bench_knn(const Options& o, int threads, const Sets& s) {
  bench_knn_shape(o, threads, s.l0, s.scan, 32, "2048 in 8192 k=32 (l0 groups)", !o.quick);
  bench_knn_shape(o, threads, s.l1, s.l0, 32, "1024 in 2048 k=32 (l1 groups)", false);
  bench_knn_shape(o, threads, uniform_points(2048, 2u), s.l0, 6, "2048 in 2048 k=6 (CV l0 query)",
                  !o.quick);
  bench_knn_shape(o, threads, s.l0, s.l0, 4, "2048 in 2048 k=4 (CV l0 self)", false);
  bench_knn_shape(o, threads, s.l0, s.l1, 8, "2048 in 1024 k=8 (upconv l0)", false);
  bench_knn_shape(o, threads, uniform_points(256, 3u), s.l2, 32,
                  "256 in 256 k=32 (coarse CV query)", true);
  bench_knn_shape(o, threads, s.l3, s.l2, 16, "64 in 256 k=16 (coarse SA groups)", true);
}

// Ball query grouping (a level configured with grouping "ball"), pyramid level 0's shape.
void bench_ball(const Options& o, int threads, const Sets& s) {
  std::vector<k::Index> idx(2048 * 32);
  k::BallQuery ball;
  ball.reserve(8192);
  ball.set_points(s.scan.data(), 8192);
  line(o, threads, "ball 2048 in 8192 k=32 set_points",
       [&] { ball.set_points(s.scan.data(), 8192); });
  line(o, threads, "ball 2048 in 8192 k=32 r=1 m search",
       [&] { ball.search(idx.data(), s.l0.data(), 2048, 1.f, 32, threads); });
  line(o, threads, "ball 2048 in 8192 k=32 r=2 m search",
       [&] { ball.search(idx.data(), s.l0.data(), 2048, 2.f, 32, threads); });
  if (threads == 1)
    line(o, threads, "ball 2048 in 8192 k=32 r=1 m ball_query_reference", [&] {
      k::ball_query_reference(idx.data(), s.l0.data(), 2048, s.scan.data(), 8192, 1.f, 32);
    });
}

// The layers' dense work at the engine's shapes.
void bench_dense(const Options& o, int threads) {
  // Cost volume level 0, step 1: the embed MLP [128, 64, 64] over 2048 x 6 pair rows of
  // [G (10), f (16), g (16)] (the concatenated form; the layer splits the first layer).
  const int pairs = 2048 * 6;
  const Weights embed({42, 128, 64, 64}, 10u), mask({144, 128, 64}, 20u),
      pyramid({6, 8, 8, 16}, 30u);
  const auto cat = normal_values(u(pairs) * 42, 11u, 1.f);
  std::vector<float> out(u(pairs) * 128),
      ws(std::max(k::mlp_parallel_scratch_floats(embed.mlp, threads),
                  k::mlp_parallel_scratch_floats(mask.mlp, threads)));
  line(o, threads, "mlp_parallel CV l0 embed 12288 x 42 -> 128-64-64", [&] {
    k::mlp_parallel(out.data(), 64, cat.data(), 42, pairs, embed.mlp, k::Activation::kRelu,
                    ws.data(), threads);
  });
  if (threads == 1 && !o.quick) {
    std::vector<float> h1(u(pairs) * 128), h2(u(pairs) * 64);
    line(o, threads, "  the same, dense_reference x 3", [&] {
      k::dense_reference(h1.data(), cat.data(), 42, pairs, embed.mlp.layer[0],
                         k::Activation::kRelu);
      k::dense_reference(h2.data(), h1.data(), 128, pairs, embed.mlp.layer[1],
                         k::Activation::kRelu);
      k::dense_reference(out.data(), h2.data(), 64, pairs, embed.mlp.layer[2],
                         k::Activation::kRelu);
    });
  }
  // The split first layer of the same: the f part once per point, the G part per pair.
  const auto f = normal_values(2048u * 16u, 12u, 1.f), geo = normal_values(u(pairs) * 10, 13u, 1.f);
  line(o, threads, "dense_parallel CV l0 embed.0 f part 2048 x 16 -> 128", [&] {
    k::dense_parallel(out.data(), 128, f.data(), 16, 2048, embed.mlp.layer[0].columns(10, 16),
                      k::Activation::kNone, false, threads);
  });
  line(o, threads, "dense_parallel CV l0 embed.0 G part += 12288 x 10 -> 128", [&] {
    k::dense_parallel(out.data(), 128, geo.data(), 10, pairs, embed.mlp.layer[0].columns(0, 10),
                      k::Activation::kRelu, true, threads);
  });
  // The other small-K products of a level-0 pair: query_geo [64] over G_ij (10) per query pair,
  // and the set upconv's x part (x_k - x_i, 3 columns of its first layer) per pair (2048 x 8).
  const Weights query_geo({10, 64}, 21u), upconv_pair({67, 128}, 22u);
  line(o, threads, "dense_parallel CV l0 query_geo 12288 x 10 -> 64", [&] {
    k::dense_parallel(out.data(), 64, geo.data(), 10, pairs, query_geo.mlp.layer[0],
                      k::Activation::kRelu, false, threads);
  });
  const auto dxyz = normal_values(2048u * 8u * 3u, 16u, 1.f);
  std::vector<float> up_out(2048u * 8u * 128u);
  line(o, threads, "dense_parallel upconv l0 x part += 16384 x 3 -> 128", [&] {
    k::dense_parallel(up_out.data(), 128, dxyz.data(), 3, 2048 * 8,
                      upconv_pair.mlp.layer[0].columns(64, 3), k::Activation::kRelu, true, threads);
  });
  // A mask MLP [128, 64] over [E_0, F_0, CM] = 144 inputs, 2048 points.
  const auto mask_in = normal_values(2048u * 144u, 14u, 1.f);
  line(o, threads, "mlp_parallel mask l0 2048 x 144 -> 128-64", [&] {
    k::mlp_parallel(out.data(), 64, mask_in.data(), 144, 2048, mask.mlp, k::Activation::kRelu,
                    ws.data(), threads);
  });
  // Pyramid level 0: MLP [8, 8, 16] over 2048 x 32 pair rows [x_j - x_c, x_j].
  const auto pyr_in = normal_values(2048u * 32u * 6u, 15u, 1.f);
  std::vector<float> pyr_out(2048u * 32u * 16u),
      pyr_ws(k::mlp_parallel_scratch_floats(pyramid.mlp, threads));
  line(o, threads, "mlp_parallel pyramid l0 65536 x 6 -> 8-8-16", [&] {
    k::mlp_parallel(pyr_out.data(), 16, pyr_in.data(), 6, 2048 * 32, pyramid.mlp,
                    k::Activation::kRelu, pyr_ws.data(), threads);
  });
}

// Cost volume reductions and pair inputs at level 0 (2048 points, k_q = 6, k_s = 4, 64 channels).
void bench_reduce_gather(const Options& o, int threads, const Sets& s) {
  const int m = 2048, kq = 6, ks = 4, c = 64;
  k::GridKnn grid;
  grid.set_points(s.l0.data(), m);
  std::vector<k::Index> query(u(m) * u(kq)), self(u(m) * u(ks)), groups(u(m) * 32);
  const auto warped = uniform_points(m, 4u);
  grid.search(query.data(), warped.data(), m, kq, 1);
  grid.search(self.data(), s.l0.data(), m, ks, 1);
  k::GridKnn scan_grid;
  scan_grid.set_points(s.scan.data(), 8192);
  scan_grid.search(groups.data(), s.l0.data(), m, 32, 1);
  const auto a = normal_values(u(m) * u(kq) * u(c), 5u, 2.f),
             e = normal_values(u(m) * u(kq) * u(c), 6u, 1.f);
  const auto e_pt = normal_values(u(m) * u(c), 7u, 1.f);
  std::vector<float> out(u(m) * u(c));
  // The reductions are serial (the layers call them inside their own blocks): threads unused.
  line(o, threads, "softmax_weighted_sum CV l0 step 1 2048x6x64 per pair", [&] {
    k::softmax_weighted_sum(out.data(), c, a.data(), c, e.data(), c, nullptr, m, kq, c);
  });
  line(o, threads, "softmax_weighted_sum CV l0 step 2 2048x4x64 gathered", [&] {
    k::softmax_weighted_sum(out.data(), c, a.data(), c, e_pt.data(), c, self.data(), m, ks, c);
  });
  if (threads == 1)
    line(o, threads, "  step 1, softmax_weighted_sum_reference", [&] {
      k::softmax_weighted_sum_reference(out.data(), a.data(), e.data(), nullptr, m, kq, c);
    });
  std::vector<float> pooled(u(c));
  line(o, threads, "softmax_points_weighted_sum pose head l0 2048x64",
       [&] { k::softmax_points_weighted_sum(pooled.data(), e_pt.data(), out.data(), m, c); });
  std::vector<float> geo(u(m) * u(kq) * 10), pair_in(u(m) * 32 * 6), pair_out(u(m) * 32 * 16);
  line(o, threads, "pair_geometry CV l0 2048x6",
       [&] { k::pair_geometry(geo.data(), warped.data(), s.l0.data(), query.data(), m, kq); });
  line(o, threads, "relative_xyz + gather_rows pyramid l0 2048x32", [&] {
    k::relative_xyz(pair_in.data(), 6, s.scan.data(), groups.data(), s.l0.data(), m, 32);
    k::gather_rows(pair_in.data() + 3, 6, s.scan.data(), 3, groups.data(), m * 32);
  });
  const auto pair_vals = normal_values(u(m) * 32 * 16, 8u, 1.f);
  line(o, threads, "max_over_neighbours pyramid l0 2048x32x16",
       [&] { k::max_over_neighbours(out.data(), 16, pair_vals.data(), 16, m, 32, 16); });
}

// The pyramid's set abstraction MLPs and their max over each group, levels 0-2: the general
// kernels (mlp, then max_over_neighbours) against narrow_mlp_max, one thread (serial kernels, as
// each block of the engine's set abstraction runs them).
void bench_narrow(const Options& o) {
  struct Level {
    const char* name;
    int groups, k;
    std::vector<int> widths;
  };
  for (const Level& lv :
       {Level{"l0", 2048, 32, {6, 8, 8, 16}}, Level{"l1", 1024, 32, {19, 16, 16, 32}},
        Level{"l2", 256, 16, {35, 32, 32, 64}}}) {
    const Weights net(lv.widths, 40u);
    const int rows = lv.groups * lv.k, in = net.mlp.in(), out = net.mlp.out();
    const auto x = normal_values(u(rows) * u(in), 41u, 1.f);
    std::vector<float> pairs(u(rows) * u(out)), pooled(u(lv.groups) * u(out));
    std::vector<float> scratch(k::mlp_scratch_floats(net.mlp, rows));
    const std::string shape = std::string(lv.name) + " " + std::to_string(lv.groups) + "x" +
                              std::to_string(lv.k) + " x " + std::to_string(in);
    line(o, 1, "set abstraction " + shape + ": mlp + max_over_neighbours", [&] {
      k::mlp(pairs.data(), out, x.data(), in, rows, net.mlp, k::Activation::kRelu, scratch.data());
      k::max_over_neighbours(pooled.data(), out, pairs.data(), out, lv.groups, lv.k, out);
    });
    line(o, 1, "set abstraction " + shape + ": narrow_mlp_max",
         [&] { k::narrow_mlp_max(pooled.data(), out, x.data(), in, lv.groups, lv.k, net.mlp); });
  }
}

// Pyramid level 0 end to end, as the engine runs it with these kernels: FPS 8192 -> 2048, GridKnn
// of the centroids in the scan (k = 32), pair inputs [x_j - x_c, x_j], MLP [8, 8, 16], max over j.
void bench_pyramid_l0(const Options& o, int threads, const Sets& s) {
  const int n = 8192, m = 2048, kk = 32;
  const Weights pyramid({6, 8, 8, 16}, 30u);
  std::vector<float> fps_ws(k::fps_workspace_floats(n)), centres(3 * u(m)), features(u(m) * 16);
  std::vector<k::Index> picks(u(m)), idx(u(m) * u(kk));
  std::vector<float> pair_in(idx.size() * 6), pair_out(idx.size() * 16);
  std::vector<float> ws(k::mlp_parallel_scratch_floats(pyramid.mlp, threads));
  k::GridKnn grid;
  grid.reserve(n);
  line(o, threads, "pyramid l0: fps + GridKnn(32) + pairs + [8,8,16] + max", [&] {
    k::fps(picks.data(), s.scan.data(), n, m, fps_ws.data(), threads);
    k::gather_rows(centres.data(), 3, s.scan.data(), 3, picks.data(), m);
    grid.set_points(s.scan.data(), n);
    grid.search(idx.data(), centres.data(), m, kk, threads);
    k::relative_xyz(pair_in.data(), 6, s.scan.data(), idx.data(), centres.data(), m, kk);
    k::gather_rows(pair_in.data() + 3, 6, s.scan.data(), 3, idx.data(), m * kk);
    k::mlp_parallel(pair_out.data(), 16, pair_in.data(), 6, m * kk, pyramid.mlp,
                    k::Activation::kRelu, ws.data(), threads);
    k::max_over_neighbours(features.data(), 16, pair_out.data(), 16, m, kk, 16);
  });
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
              std::thread::hardware_concurrency(), omp_get_max_threads(),
              Eigen::SimdInstructionSetsInUse());
  double load[3] = {0, 0, 0};
  if (getloadavg(load, 3) == 3)
    std::printf("  load average at start: %.2f %.2f %.2f\n", load[0], load[1], load[2]);
  std::printf("  timing: 2 warm-up runs, then >= 5 runs for %.2f s per case; milliseconds\n\n",
              o.budget_s);
  const Sets sets;
  for (const int t : o.threads) {
    std::printf("== %d thread%s ==\n", t, t == 1 ? "" : "s");
    std::printf("  %-62s %2s %9s %9s %9s %9s %4s\n", "case", "th", "median", "p90", "min",
                "cpu med", "reps");
    bench_fps(o, t, sets);
    bench_knn(o, t, sets);
    bench_ball(o, t, sets);
    bench_dense(o, t);
    bench_reduce_gather(o, t, sets);
    bench_pyramid_l0(o, t, sets);
    if (t == 1) bench_narrow(o);
    std::printf("\n");
  }
  if (getloadavg(load, 3) == 3)
    std::printf("load average at end: %.2f %.2f %.2f\n", load[0], load[1], load[2]);
  return 0;
}
