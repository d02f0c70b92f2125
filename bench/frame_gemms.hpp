#pragma once
// The matrix products one DSLO frame executes, shape by shape, as the engine runs them
// (issue 15: the FLOP count and the GEMM bound of dslo_bench).
//
// What is listed: every matrix product the engine issues through kernels::linear / dense /
// dense_parallel / mlp / mlp_parallel (kernels/dense.cpp) for one push of the stream, with the
// first layers split as kernels/layers/ splits them:
//   cost volume embed.0 [G_ij, f_i, g_j]:   G per query pair (10 -> H), f per source point,
//                                           g per reference point (C -> H each, the bias there);
//   cost volume self_attn.0 [geo, f_i, e_k]: geo per self pair (64 -> H2), f and e per point;
//   set upconv pair.0 [h_k, x_k - x_i]:     h per coarse point (64 -> H), x per pair (3 -> H).
// The widths come from the network's own layer table (network::for_each_layer, which also sizes
// the weights a file must hold), the row counts from the config (points, k) and the stream's
// options; the blocking (rows per product, whether a parallel region runs the blocks) is the
// layers' (kernels::kRowBlock for the per-point products, layers::queries_per_block(k) * k rows
// for the pair products, one serial product for the relay and the pose heads).
//
// What is counted: a multiply-add is 2 FLOP, so a product of (rows, in) by (in, out) is
// 2 * rows * in * out. Not counted (not matrix products): the bias and activation passes, the
// adding of the split parts at each pair (layers' add_pair_parts, gather_rows), the gate
// arithmetic of the GRU / LSTM, softmax and max reductions, FPS, kNN, warps and preprocessing.
// The count is of the shapes, not a measurement: it does not see frames that fail the health
// check (those restart the stream: the next pair runs the coarse estimate without relay).
#include <cstdint>
#include <string>
#include <vector>

#include "dslo/config.hpp"

namespace dslo::bench {

/// Which push of a stream: the first frame only builds its pyramid; the
/// first pair runs the coarse estimate and has no relayed state; a steady-state frame follows
/// the options.
enum class FrameKind { kFirstFrame, kFirstPair, kSteady };

/// The stages of dslo::StageTimings a product belongs to.
enum class Stage { kPyramid, kCoarse, kLevel3, kLevel2, kLevel1, kLevel0 };
const char* stage_name(Stage stage);

/// One matrix product of a frame: Y (rows, out) = X (rows, in) W^T, where W is columns
/// [col0, col0 + in) of the layer `layer` (its whole width when not split).
struct Gemm {
  std::string layer;  ///< canonical layer name (docs/layer_graph.md), e.g. "cv.l0.embed.0"
  std::string part;   ///< "" or the split part: "geo", "f", "g", "e", "h", "xyz"
  Stage stage = Stage::kPyramid;
  std::int64_t rows = 0;  ///< rows over the whole frame (points or point pairs)
  int in = 0, out = 0;
  int col0 = 0;             ///< first column of the layer's weight this product reads
  int layer_in = 0;         ///< the layer's whole input width
  int block_rows = 0;       ///< rows per product call (the engine cuts `rows` into such blocks)
  bool parallel = false;    ///< the blocks run in a parallel region (else one serial loop)
  bool accumulate = false;  ///< Y += (a split part added onto the gathered per-point parts)
  [[nodiscard]] double flops() const {
    return 2.0 * static_cast<double>(rows) * static_cast<double>(in) * static_cast<double>(out);
  }
};

/// Every product of one push of `kind`, in the engine's order. `split` false: the nominal count
/// of the layer graph instead, every split first layer one product over its whole concatenated
/// input at the pair rows (what the engine does not execute). Throws dslo::Error when the config
/// breaks network::validate_config (a config the engine would refuse).
std::vector<Gemm> frame_gemms(const ModelConfig& config, const OdometryOptions& options,
                              FrameKind kind, bool split = true);

/// FLOPs of the products, in total and by stage.
struct GemmFlops {
  double pyramid = 0, coarse = 0, level3 = 0, level2 = 0, level1 = 0, level0 = 0;
  [[nodiscard]] double total() const {
    return pyramid + coarse + level3 + level2 + level1 + level0;
  }
};
GemmFlops sum_flops(const std::vector<Gemm>& gemms);

/// `config` with N = num_points and every level's size scaled by num_points / config.num_points
/// (rounded to the nearest integer, at least 1); every k unchanged. Throws dslo::Error naming N,
/// the scaled sizes and the rule it breaks when the engine would refuse the result.
ModelConfig scaled_config(const ModelConfig& config, int num_points);

}  // namespace dslo::bench
