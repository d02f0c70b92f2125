#pragma once
// Farthest point sampling (docs/network.md "Point feature pyramid"; docs/layer_graph.md decision
// 2).
#include <atomic>
#include <cstddef>

#include "kernels/types.hpp"

namespace dslo::kernels {

/// Blocks of the spatial grid fps() sorts n points into (at most n / 32 + 2).
constexpr int fps_max_blocks(int n) { return (n < 0 ? 0 : n) / 32 + 2; }

/// Floats of workspace fps() needs for a set of n points: 5 * n (a structure-of-arrays copy of
/// the points in block order, the running minimum squared distance, the original indices) plus
/// 10 per block and one.
constexpr std::size_t fps_workspace_floats(int n) {
  return 5u * static_cast<std::size_t>(n < 0 ? 0 : n) +
         10u * static_cast<std::size_t>(fps_max_blocks(n)) + 1u;
}

/// Farthest point sampling of m indices out of n points.
///   out_idx   (m)      picked indices, in pick order; out_idx[0] == 0
///   xyz       (n, 3)   points
///   workspace (fps_workspace_floats(n)) caller-owned scratch, contents ignored and overwritten
/// Rule: min_d2 starts at +inf for every point; the first pick is index 0; each later pick is the
/// index with the largest min_d2 after the update by the previous pick, lowest index on ties.
/// d2 = (dx*dx + dy*dy) + dz*dz in float32 with dx = point - pick (the pick is the query), no FMA,
/// so the picks equal the PyTorch reference bit for bit. When m > n, or with duplicate points,
/// the rule is applied literally (picks may repeat once every min_d2 is 0).
/// Requires 1 <= n < 2^24, 0 <= m. The points are sorted into a grid of ~64-point blocks with
/// bounding boxes; a pick updates only the blocks whose exact float32 box bound is below their
/// largest min_d2 (any other block's min_d2 provably cannot change), 16 lanes at a time with
/// AVX-512 (a portable loop without). Worst case O(n * m), typically far less once the picks
/// are dense; the result is exactly the plain rule's (fps_reference).
/// Threads: serial by design. num_threads is accepted and ignored: a pick is ~0.6 us of work
/// for the engine's 8192 points, less than the barrier a parallel pick would need (measured
/// with the earlier all-points kernel: 2 threads with one barrier per pick took 84-98 ms on
/// the shared 2-core machine against 8 ms serial). Call it from several threads at once for
/// several sets instead (distinct outputs and workspaces). Allocates nothing.
/// Throws std::invalid_argument on bad sizes.
///   out_xyz   (m, 3)   or nullptr: the picked points, row s = xyz row out_idx[s]
///   picked    or nullptr: the picks published so far, for a reader on another thread: after a
///             release store of p (every few picks, and m at the end, also when m == 0), rows
///             [0, p) of out_idx and out_xyz are final (a reader loads it with acquire), so a
///             consumer can start on the first centroids while the later ones are picked
///             (src/network/network.cpp: the level-0 groups behind the level-0 FPS).
void fps(Index* out_idx, const float* xyz, int n, int m, float* workspace, int num_threads,
         float* out_xyz = nullptr, std::atomic<int>* picked = nullptr);

/// Plain serial reference of fps(), written for obviousness (tests compare the two).
void fps_reference(Index* out_idx, const float* xyz, int n, int m);

}  // namespace dslo::kernels
