#pragma once
// Point-wise MLPs: chains of 1x1 layers as row-block matrix products (network.md "MLP [a, b]",
// BatchNorm already folded; docs/layer_graph.md "Tensor naming").
//
// Threading and determinism (both entry points): the rows are cut into fixed blocks of
// kMlpRowBlock rows, independent of the thread count; OpenMP distributes whole blocks and each
// block runs the whole chain with serial Eigen GEMMs (dslo_kernels builds and exports
// EIGEN_DONT_PARALLELIZE, so Eigen never opens its own OpenMP regions). A row's result
// therefore depends only on its block, never on the thread count: results are bitwise
// identical for any num_threads. Matrix products may use FMA.
#include <cstddef>

#include "kernels/gather.hpp"
#include "kernels/types.hpp"

namespace dslo::kernels {

/// One 1x1 layer: y = W x + b, weight (out, in) row-major (PyTorch order), bias (out).
struct DenseLayer {
  const float* weight = nullptr;
  const float* bias = nullptr;  ///< nullptr = no bias
  int out = 0;
  int in = 0;
};

/// Activation after the last layer. Every earlier layer is followed by ReLU (an MLP [a, b, c]);
/// kNone on the last makes the chain end in a Linear (relay outputs, heads, gates before their
/// sigmoid/tanh, which the caller applies).
enum class LastActivation { kRelu, kNone };

constexpr int kMlpRowBlock = 256;

/// Floats of workspace mlp_forward() needs (depends on the widths and the thread count only).
std::size_t mlp_workspace_floats(const DenseLayer* layers, int num_layers, int num_threads);

/// out (rows, layers[last].out) = chain(in), in (rows, layers[0].in) with row stride in_stride
/// (0 = layers[0].in). Consecutive layers must chain (layers[l].in == layers[l-1].out), else
/// std::invalid_argument. workspace: mlp_workspace_floats(layers, num_layers, num_threads)
/// floats, caller-owned. out must not alias in. Allocates nothing.
void mlp_forward(float* out, const float* in, int in_stride, int rows, const DenseLayer* layers,
                 int num_layers, LastActivation last, float* workspace, int num_threads);

/// Floats of workspace pair_mlp_forward() needs: m * out0 when there is a per-query part,
/// + n_neighbour_rows * out0 when there is a per-neighbour part, + per-thread block buffers.
std::size_t pair_mlp_workspace_floats(const InputPart* parts, int num_parts, int m,
                                      int n_neighbour_rows, const DenseLayer* layers,
                                      int num_layers, int num_threads);

/// MLP over the pairs of an (m, k) neighbour table with a split first layer, so the
/// concatenated input is never built:  W [a; b; c] = W_a a + W_b b + W_c c  where each part's
/// weight block is the columns [part.column, part.column + part.width) of layers[0].weight.
///   per-query parts:     one GEMM over the m query rows (m, out0), broadcast to their k pairs;
///   per-neighbour parts: one GEMM over the n_neighbour_rows rows of the searched set
///                        (n, out0), gathered by idx (the cheap side when n*k > m, or for
///                        reused neighbours: cost volume step 2 and set upconv);
///   per-pair parts:      a GEMM over the pair rows of each block.
/// Sum + bias, ReLU, then layers[1..] as in mlp_forward().
/// Columns of layers[0] that no part covers multiply an implicit zero input (e.g. the relayed
/// state c' = E' = 0 of a first pair: just omit that part). With k == 1 and only per-query
/// parts this is a point-wise layer over a concatenation that is never materialised.
///   out (m * k, layers[last].out), row i*k + j. idx (m, k), entries in [0, n_neighbour_rows);
///   may be nullptr when no part is kPerNeighbour.
/// Parts must lie inside [0, layers[0].in) and not overlap (std::invalid_argument).
/// Per-query and per-neighbour partials are summed in part order, then added to the pair sum,
/// so results differ from mlp_forward() on the concatenation only by float rounding.
void pair_mlp_forward(float* out, const InputPart* parts, int num_parts, const Index* idx, int m,
                      int k, int n_neighbour_rows, const DenseLayer* layers, int num_layers,
                      LastActivation last, float* workspace, int num_threads);

/// Plain serial reference of mlp_forward(): triple loops in double accumulation. Allocates.
void mlp_reference(float* out, const float* in, int rows, const DenseLayer* layers,
                   int num_layers, LastActivation last);

}  // namespace dslo::kernels
