// The selection kernels (kernels/fps.hpp, kernels/knn.hpp, kernels/ball_query.hpp) on numpy
// arrays, for the trainer: the same indices as python/dslo_ref/selection.py (the kernels' tie
// rules are the reference's, docs/layer_graph.md decisions 2-4), int64 like the reference's.
// A batch (B, n, 3) runs as B independent sets: one set a thread when there are at least as many
// sets as threads, else one set after another with the kernel's own threads (kNN, ball query);
// every result is independent of the thread count. The GIL is released while they run.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "kernels/ball_query.hpp"
#include "kernels/fps.hpp"
#include "kernels/knn.hpp"
#include "kernels/parallel.hpp"
#include "kernels/types.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace dslo::python {
namespace {

using kernels::Index;
using kernels::sz;
// Any float32 array on the CPU; nanobind copies one of another dtype or layout into this form.
using PointsIn = nb::ndarray<const float, nb::c_contig, nb::device::cpu>;
using IndicesOut = nb::ndarray<nb::numpy, std::int64_t>;

/// (n, 3) or (B, n, 3) point sets.
struct Sets {
  const float* xyz = nullptr;
  int batch = 1, n = 0;
  bool batched = false;
};

Sets as_sets(const PointsIn& a, const char* name) {
  const std::size_t nd = a.ndim();
  if ((nd != 2 && nd != 3) || a.shape(nd - 1) != 3)
    value_error(std::string(name) + ": expected an (n, 3) or (B, n, 3) array of points");
  Sets s;
  s.batched = nd == 3;
  const std::size_t batch = s.batched ? a.shape(0) : 1, n = a.shape(nd - 2);
  if (n >= (std::size_t{1} << 24) || batch >= (std::size_t{1} << 31))
    value_error(std::string(name) + ": too many points (n < 2^24)");
  s.batch = static_cast<int>(batch);
  s.n = static_cast<int>(n);
  s.xyz = a.data();
  return s;
}

/// The (B, m, k) int64 result of int32 indices (or (m, k) for unbatched input; no k for fps).
IndicesOut to_int64(const std::vector<Index>& idx, const Sets& s, std::size_t m, std::size_t k) {
  auto* data = new std::int64_t[idx.size()];
  for (std::size_t i = 0; i < idx.size(); ++i) data[i] = idx[i];
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<std::int64_t*>(p); });
  std::size_t shape[3];
  std::size_t nd = 0;
  if (s.batched) shape[nd++] = sz(s.batch);
  shape[nd++] = m;
  if (k) shape[nd++] = k;
  return IndicesOut(data, nd, shape, owner);
}

/// The batch as B sets: parallel over sets (each kernel on one thread) when there are at least
/// as many sets as threads, else serial over sets with `threads` inside each kernel call.
template <typename PerSet>
void over_sets(int batch, int num_threads, PerSet&& per_set) {
  const int threads = kernels::resolve_threads(num_threads);
  if (batch >= threads) {
    kernels::parallel_for(batch, threads, [&](int b, int thread) { per_set(b, thread, 1); });
  } else {
    for (int b = 0; b < batch; ++b) per_set(b, 0, threads);
  }
}

IndicesOut fps(const PointsIn& points, int m, int num_threads) {
  const Sets s = as_sets(points, "points");
  if (m < 0 || m > s.n)
    value_error("fps: cannot sample " + std::to_string(m) + " of " + std::to_string(s.n) +
                " points");
  std::vector<Index> idx(sz(s.batch) * sz(m));
  if (m > 0) {
    nb::gil_scoped_release release;
    const int threads = kernels::resolve_threads(num_threads);
    std::vector<std::vector<float>> workspace(sz(threads));
    kernels::parallel_for(s.batch, threads, [&](int b, int thread) {
      auto& ws = workspace[sz(thread)];
      ws.resize(kernels::fps_workspace_floats(s.n));
      kernels::fps(&idx[sz(b) * sz(m)], s.xyz + sz(b) * sz(s.n) * 3, s.n, m, ws.data(), 1);
    });
  }
  return to_int64(idx, s, sz(m), 0);
}

/// Query and point sets of one call: both batched with the same B, or both unbatched.
void check_pair(const Sets& q, const Sets& p, const char* what) {
  if (q.batched != p.batched || q.batch != p.batch)
    value_error(std::string(what) +
                ": query and points must both be (m, 3) and (n, 3), or (B, m, 3) and (B, n, 3) "
                "with the same B");
  if (p.n < 1) value_error(std::string(what) + ": no points to search");
}

IndicesOut knn(const PointsIn& query, const PointsIn& points, int k, int num_threads) {
  const Sets q = as_sets(query, "query"), p = as_sets(points, "points");
  check_pair(q, p, "knn");
  if (k < 1) value_error("knn: need k >= 1");
  std::vector<Index> idx(sz(q.batch) * sz(q.n) * sz(k));
  {
    nb::gil_scoped_release release;
    auto out = [&](int b) { return &idx[sz(b) * sz(q.n) * sz(k)]; };
    auto qs = [&](int b) { return q.xyz + sz(b) * sz(q.n) * 3; };
    auto ps = [&](int b) { return p.xyz + sz(b) * sz(p.n) * 3; };
    if (k > kernels::GridKnn::kMaxK) {
      // Beyond the grid's stack buffer: the plain kernel (full sort), same order.
      over_sets(q.batch, num_threads, [&](int b, int, int) {
        kernels::knn_reference(out(b), nullptr, qs(b), q.n, ps(b), p.n, k);
      });
    } else {
      std::vector<kernels::GridKnn> grids(sz(kernels::resolve_threads(num_threads)));
      over_sets(q.batch, num_threads, [&](int b, int thread, int inner) {
        auto& grid = grids[sz(thread)];
        grid.set_points(ps(b), p.n);
        if (q.n > 0) grid.search(out(b), qs(b), q.n, k, inner);
      });
    }
  }
  return to_int64(idx, q, sz(q.n), sz(k));
}

IndicesOut ball_query(const PointsIn& query, const PointsIn& points, float radius, int k,
                      int num_threads) {
  const Sets q = as_sets(query, "query"), p = as_sets(points, "points");
  check_pair(q, p, "ball_query");
  if (k < 1 || !(radius >= 0.f)) value_error("ball_query: need k >= 1 and radius >= 0");
  std::vector<Index> idx(sz(q.batch) * sz(q.n) * sz(k));
  {
    nb::gil_scoped_release release;
    std::vector<kernels::BallQuery> balls(sz(kernels::resolve_threads(num_threads)));
    over_sets(q.batch, num_threads, [&](int b, int thread, int inner) {
      auto& ball = balls[sz(thread)];
      ball.set_points(p.xyz + sz(b) * sz(p.n) * 3, p.n);
      if (q.n > 0)
        ball.search(&idx[sz(b) * sz(q.n) * sz(k)], q.xyz + sz(b) * sz(q.n) * 3, q.n, radius, k,
                    inner);
    });
  }
  return to_int64(idx, q, sz(q.n), sz(k));
}

}  // namespace

void bind_selection(nb::module_& m) {
  m.def("fps", &fps, "points"_a, "m"_a, nb::kw_only(), "num_threads"_a = 0,
        "Farthest point sampling: (n, 3) -> (m,) or (B, n, 3) -> (B, m) int64 indices, the "
        "first pick 0, each next the largest min d2, lowest index on ties; m <= n");
  m.def("knn", &knn, "query"_a, "points"_a, "k"_a, nb::kw_only(), "num_threads"_a = 0,
        "k nearest points of each query: (m, 3), (n, 3) -> (m, k), or batched (B, m, k) int64; "
        "by d2 then index; k > n pads with the nearest");
  m.def("ball_query", &ball_query, "query"_a, "points"_a, "radius"_a, "k"_a, nb::kw_only(),
        "num_threads"_a = 0,
        "The first k points in index order with d2 <= radius^2: (m, k) or (B, m, k) int64; a "
        "short group padded with its first member, an empty one filled with the nearest point");
}

}  // namespace dslo::python
