#pragma once
// Farthest point sampling (network.md "Point feature pyramid"; docs/layer_graph.md decision 2).
#include <cstddef>

#include "kernels/types.hpp"

namespace dslo::kernels {

/// Floats of workspace fps() needs for a set of n points: 4 * n (a structure-of-arrays copy of
/// the points and the running minimum squared distance).
constexpr std::size_t fps_workspace_floats(int n) { return 4u * static_cast<std::size_t>(n < 0 ? 0 : n); }

/// Farthest point sampling of m indices out of n points.
///   out_idx   (m)      picked indices, in pick order; out_idx[0] == 0
///   xyz       (n, 3)   points
///   workspace (fps_workspace_floats(n)) caller-owned scratch, contents ignored and overwritten
/// Rule: min_d2 starts at +inf for every point; the first pick is index 0; each later pick is the
/// index with the largest min_d2 after the update by the previous pick, lowest index on ties.
/// d2 = (dx*dx + dy*dy) + dz*dz in float32 with dx = point - pick (the pick is the query), no FMA,
/// so the picks equal the PyTorch reference bit for bit. When m > n, or with duplicate points,
/// the rule is applied literally (picks may repeat once every min_d2 is 0).
/// Requires 1 <= n, 0 <= m. Complexity O(n * m): one pass of 16-wide AVX-512 updates per pick
/// (portable loop without AVX-512), the workspace staying in L2 for the engine's sizes.
/// Threads: only for n >= 2 * 32768 points (below that a pick is cheaper than the barrier it
/// would need); then one OpenMP region, each thread owning a fixed contiguous chunk of points
/// that it updates and searches for its own (max, lowest index), combined in index order with
/// the same rule, so the picks are the unique rule-defined ones for every thread count.
/// Allocates nothing. Throws std::invalid_argument on bad sizes.
/// Thread-safe for concurrent calls with distinct outputs and workspaces.
void fps(Index* out_idx, const float* xyz, int n, int m, float* workspace, int num_threads);

/// Plain serial reference of fps(), written for obviousness (tests compare the two).
void fps_reference(Index* out_idx, const float* xyz, int n, int m);

}  // namespace dslo::kernels
