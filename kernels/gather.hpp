#pragma once
// Gathers and pair inputs (network.md: set abstraction, cost volume, set upconv, relay).
// A "pair" is (query i, neighbour slot j) of an (m, k) neighbour table; pair rows are laid out
// row r = i * k + j, so the k pairs of one query are contiguous.
#include "kernels/types.hpp"

namespace dslo::kernels {

/// Where the rows of one input part of a pair (or point) input come from.
enum class PartSource {
  kPerQuery,      ///< data (m, width): row i is shared by the k pairs of query i (e.g. f_i)
  kPerNeighbour,  ///< data (n, width): row idx[i, j] of the searched set (e.g. g_j, x_j)
  kPerPair,       ///< data (m * k, width): one row per pair (e.g. x_j - x_c, G_ij)
};

/// One part of a concatenated input: it occupies columns [column, column + width) of the
/// concatenated row (and of the first layer's weight, see mlp.hpp). `stride` is the distance in
/// floats between consecutive rows of `data` (>= width; 0 means width), so a part can be a
/// column slice of a wider array.
struct InputPart {
  PartSource source = PartSource::kPerPair;
  const float* data = nullptr;
  int width = 0;
  int column = 0;
  int stride = 0;
};

/// out (count, C) row r = src row idx[r]; src (n, C). O(count * C). Allocates nothing.
/// Threads: OpenMP over rows (thread-count independent: a pure copy).
void gather_rows(float* out, const float* src, int C, const Index* idx, int count,
                 int num_threads);

/// Relative coordinates of every pair: out (m, k, 3) = xyz[idx[i, j]] - centres[i] (x_j - x_c).
/// xyz (n, 3) the searched set, centres (m, 3), idx (m, k). Exact float32 subtraction.
/// Serial (memory-bound and cheap next to the MLP it feeds). Allocates nothing.
void relative_xyz(float* out, const float* xyz, const Index* idx, const float* centres, int m,
                  int k);

/// Pair geometry of the cost volume (docs/layer_graph.md, G_ij), out (m, k, 10) =
/// [p_i (3), q_j (3), q_j - p_i (3), |q_j - p_i| (1)], |v| = sqrt((vx*vx + vy*vy) + vz*vz)
/// in float32 without FMA (no epsilon). p (m, 3) queries, q (n, 3) searched set, idx (m, k).
/// Serial. Allocates nothing.
void pair_geometry(float* out, const float* p, const float* q, const Index* idx, int m, int k);

/// Materialises a concatenated pair input: out (m * k, out_width), row i*k + j holds each part's
/// row (per query: data[i], per neighbour: data[idx[i, j]], per pair: data[i*k + j]) at the
/// part's columns; columns no part covers are set to 0. Parts must lie inside [0, out_width) and
/// not overlap (std::invalid_argument otherwise). idx may be nullptr when no part is
/// kPerNeighbour. Prefer pair_mlp_forward() (mlp.hpp), which never builds this matrix; this is
/// for the reference and for consumers that need the concatenation itself.
/// Threads: OpenMP over queries. Allocates nothing.
void concat_pair_input(float* out, int out_width, const InputPart* parts, int num_parts,
                       const Index* idx, int m, int k, int num_threads);

}  // namespace dslo::kernels
