#pragma once
// Gathers and pair inputs (docs/network.md: set abstraction, cost volume, set upconv, relay).
// A "pair" is (query i, neighbour slot j) of an (m, k) neighbour table; pair rows are laid out
// row r = i * k + j, so the k pairs of one query are contiguous. Every output may be a column
// slice of a wider array: `ld_out` is its row stride in floats. All serial (the layers call them
// inside their own parallel blocks) and allocation-free.
#include "kernels/types.hpp"

namespace dslo::kernels {

/// out[r, 0:c] = src[idx[r], 0:c] for r < count; out rows ld_out floats apart, src (n, c).
void gather_rows(float* out, int ld_out, const float* src, int c, const Index* idx, int count);

/// out[r, 0:cols] = src[r, 0:cols] for r < rows (a block copy between strided arrays; what a
/// concatenation [a, b, c] is made of).
void copy_rows(float* out, int ld_out, const float* src, int ld_src, int rows, int cols);

/// Relative coordinates of every pair: out[i*k + j, 0:3] = xyz[idx[i*k + j]] - centres[i]
/// (x_j - x_c), exact float32 subtraction. xyz (n, 3) the searched set, centres (m, 3).
void relative_xyz(float* out, int ld_out, const float* xyz, const Index* idx, const float* centres,
                  int m, int k);

/// Pair geometry of the cost volume (docs/layer_graph.md, G_ij), out (m * k, 10) rows
/// [p_i (3), q_j (3), q_j - p_i (3), |q_j - p_i| (1)], |v| = sqrt((vx*vx + vy*vy) + vz*vz) in
/// float32 without FMA (no epsilon). p (m, 3) queries, q (n, 3) searched set, idx (m, k).
void pair_geometry(float* out, const float* p, const float* q, const Index* idx, int m, int k);

}  // namespace dslo::kernels
