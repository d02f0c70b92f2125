#include "kernels/layers/set_abstraction.hpp"

#include <algorithm>

#include "kernels/gather.hpp"
#include "kernels/narrow_mlp.hpp"
#include "kernels/parallel.hpp"
#include "kernels/reduce.hpp"

namespace dslo::layers {
namespace {

// Per-thread scratch: pair inputs (rows, 3 + c_in), MLP ping-pong, pair outputs (rows, out).
std::size_t per_thread_floats(const kernels::Mlp& mlp, int k) {
  const std::size_t rows = sz(queries_per_block(k) * k);
  return rows * sz(mlp.in()) + kernels::mlp_scratch_floats(mlp, static_cast<int>(rows)) +
         rows * sz(mlp.out());
}

}  // namespace

std::size_t set_abstraction_workspace_floats(const kernels::Mlp& mlp, int k, int num_threads) {
  return sz(kernels::resolve_threads(num_threads)) * per_thread_floats(mlp, k);
}

std::size_t set_abstraction_thread_floats(const kernels::Mlp& mlp, int k) {
  return per_thread_floats(mlp, k);
}

void set_abstraction_block(float* out, const float* centroids, int m, const PointSet& grouped,
                           const Neighbours& groups, const kernels::Mlp& net, int b,
                           float* thread_workspace) {
  const int k = groups.k, per_block = queries_per_block(k);
  const int in_width = 3 + grouped.c, out_width = net.out();
  const int c0 = b * per_block, count = std::min(per_block, m - c0), rows = count * k;
  const bool narrow = kernels::narrow_mlp_vectorised() && kernels::narrow_mlp_fits(net);
  float* pair_in = thread_workspace;
  float* pair_out = pair_in + sz(per_block * k) * sz(in_width);
  float* mlp_scratch = pair_out + sz(per_block * k) * sz(out_width);
  // Pair inputs [x_j - x_c, f_j], one row per (centroid, member).
  kernels::relative_xyz(pair_in, in_width, grouped.xyz, groups.row(c0), centroids + 3 * sz(c0),
                        count, k);
  kernels::gather_rows(pair_in + 3, in_width, grouped.feat, grouped.c, groups.row(c0), rows);
  if (narrow) {  // the pyramid's narrow levels: the MLP and the max in one pass
    kernels::narrow_mlp_max(out + sz(c0) * sz(out_width), out_width, pair_in, in_width, count, k,
                            net);
    return;
  }
  kernels::mlp(pair_out, out_width, pair_in, in_width, rows, net, kernels::Activation::kRelu,
               mlp_scratch);
  kernels::max_over_neighbours(out + sz(c0) * sz(out_width), out_width, pair_out, out_width, count,
                               k, out_width);
}

void set_abstraction(float* out, const float* centroids, int m, const PointSet& grouped,
                     const Neighbours& groups, const kernels::Mlp& net, float* workspace,
                     kernels::Team& team) {
  float* mine = workspace + per_thread_floats(net, groups.k) * sz(team.rank());
  team.for_each(block_count(m, queries_per_block(groups.k)), [&](int b) {
    set_abstraction_block(out, centroids, m, grouped, groups, net, b, mine);
  });
}

void set_abstraction(float* out, const float* centroids, int m, const PointSet& grouped,
                     const Neighbours& groups, const kernels::Mlp& net, float* workspace,
                     int num_threads) {
  const int blocks = block_count(m, queries_per_block(groups.k));
  kernels::parallel_region(blocks > 1 ? num_threads : 1, [&](kernels::Team& team) {
    set_abstraction(out, centroids, m, grouped, groups, net, workspace, team);
  });
}

}  // namespace dslo::layers
