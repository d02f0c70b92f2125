#pragma once
// The analytic multiply-add count of one DSLO frame, from the model config alone.
// Counts every MLP / Linear layer of docs/layer_graph.md as rows x in x out x 2 FLOPs, with
// rows = the number of points (or point-neighbour pairs) the layer runs on. Selections (FPS,
// kNN), softmax, max-pooling, gathers and warps are not counted: this is the dense work.
// An engine that factors the per-point part of a pair layer's first matrix out of the pair
// loop does fewer FLOPs than this nominal count; the figure is the graph's, not a measurement.
#include "dslo/config.hpp"

namespace dslo::tools {

/// Which pushes of a stream: the first frame only builds its pyramid; the first pair runs the
/// coarse estimate and has no relayed state; a steady-state frame follows the options.
enum class FrameKind { kFirstFrame, kFirstPair, kSteady };

/// FLOPs by the stages of dslo::StageTimings.
struct FrameFlops {
  double pyramid = 0, coarse = 0, level3 = 0, level2 = 0, level1 = 0, level0 = 0;
  [[nodiscard]] double total() const noexcept {
    return pyramid + coarse + level3 + level2 + level1 + level0;
  }
};

FrameFlops frame_flops(const ModelConfig& config, const OdometryOptions& options, FrameKind kind);

/// FLOPs of an MLP / Linear chain `widths` = {in, out_1, out_2, ...} applied to `rows` rows.
double chain_flops(double rows, std::initializer_list<int> widths);

}  // namespace dslo::tools
