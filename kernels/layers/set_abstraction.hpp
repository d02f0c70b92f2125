#pragma once
// Set abstraction (docs/network.md "Point feature pyramid", and the coarse estimate's set
// abstraction of "Level 3"): for each centroid c and its group of k points j,
//   out_c = max_j MLP([x_j - x_c (3), f_j (c_in)])
// (pyramid level 0 passes the points themselves as f_j: [x_j - x_c, x_j]).
#include <cstddef>

#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"
#include "kernels/parallel.hpp"

namespace dslo::layers {

/// Floats of workspace set_abstraction() needs.
std::size_t set_abstraction_workspace_floats(const kernels::Mlp& mlp, int k, int num_threads);

///   out        (m, mlp.out())  max-pooled features of each centroid
///   centroids  (m, 3)
///   grouped    the grouped set: xyz (n, 3), features (n, c) with c == mlp.in() - 3
///   groups     (m, k) indices into the grouped set
/// Threads: OpenMP over fixed blocks of centroids; thread-count independent. Allocates nothing.
void set_abstraction(float* out, const float* centroids, int m, const PointSet& grouped,
                     const Neighbours& groups, const kernels::Mlp& mlp, float* workspace,
                     int num_threads);
/// The same, this team thread's share only (inside a region; no barrier): blocks b of
/// queries_per_block(k) centroids, team.for_each(block_count(m, per_block)), so a step over the
/// same blocks just before (the groups' search) needs no barrier. `workspace` as above for the
/// team's size.
void set_abstraction(float* out, const float* centroids, int m, const PointSet& grouped,
                     const Neighbours& groups, const kernels::Mlp& mlp, float* workspace,
                     kernels::Team& team);
/// Floats of one thread's part of the workspace (set_abstraction_block's `thread_workspace`).
std::size_t set_abstraction_thread_floats(const kernels::Mlp& mlp, int k);
/// One block b of the above (centroids [b * per_block, ...), per_block = queries_per_block(k)):
/// `centroids` and `out` as above (only the block's rows read and written), on one thread's
/// workspace. For a step whose blocks do not all become ready at once (Team::for_each_claimed).
void set_abstraction_block(float* out, const float* centroids, int m, const PointSet& grouped,
                           const Neighbours& groups, const kernels::Mlp& mlp, int b,
                           float* thread_workspace);

}  // namespace dslo::layers
