#include "flops.hpp"

#include <array>

namespace dslo::tools {

double chain_flops(double rows, std::initializer_list<int> widths) {
  double flops = 0;
  const int* w = widths.begin();
  for (std::size_t i = 0; i + 1 < widths.size(); ++i) {
    flops += rows * static_cast<double>(w[i]) * static_cast<double>(w[i + 1]) * 2.0;
  }
  return flops;
}

namespace {

constexpr std::array<int, 4> kFeatureWidth = {16, 32, 64, 128};  // C_l, layer_graph.md

/// CV(S, R; k_q, k_s) on n source points with C-wide features (docs/network.md, "Attentive cost
/// volume").
double cost_volume_flops(double n, int C, int k_query, int k_self) {
  const double pairs_q = n * k_query, pairs_s = n * k_self;
  return chain_flops(pairs_q, {10 + 2 * C, 128, 64, 64})  // CV.embed
         + chain_flops(pairs_q, {10, 64})                 // CV.query_geo
         + chain_flops(pairs_q, {128, 128, 64})           // CV.query_attn
         + chain_flops(pairs_s, {10, 64})                 // CV.self_geo
         + chain_flops(pairs_s, {128 + C, 128, 64});      // CV.self_attn
}

double head_flops() {  // head.H.{hidden, rotation, translation} on the pooled 64-vector
  return chain_flops(1, {64, 256}) + chain_flops(1, {256, 4}) + chain_flops(1, {256, 3});
}

double pyramid_flops(const ModelConfig& c) {
  double flops = 0;
  int in = 6;  // level 0: [x_j - x_c, x_j]
  for (int l = 0; l < 4; ++l) {
    const int C = kFeatureWidth[static_cast<std::size_t>(l)];
    const auto& level = c.levels[static_cast<std::size_t>(l)];
    const double rows = static_cast<double>(level.points) * level.k;
    if (l == 0) {
      flops += chain_flops(rows, {in, 8, 8, 16});  // pyramid.l0.mlp
    } else {
      const int prev = kFeatureWidth[static_cast<std::size_t>(l - 1)];
      flops += chain_flops(rows, {3 + prev, prev, prev, C});  // pyramid.l{l}.mlp
    }
  }
  return flops;
}

}  // namespace

FrameFlops frame_flops(const ModelConfig& c, const OdometryOptions& options, FrameKind kind) {
  FrameFlops f;
  const double n3 = c.levels[3].points;
  // The new frame's pyramid, every push; without reuse the reference's pyramid again.
  f.pyramid = pyramid_flops(c);
  if (kind == FrameKind::kFirstFrame) return f;
  if (!options.reuse_pyramid) f.pyramid *= 2;

  const bool coarse = kind == FrameKind::kFirstPair || !options.sequential_init;
  if (coarse) {
    f.coarse =
        cost_volume_flops(c.levels[2].points, 64, c.coarse_k_query, c.coarse_k_self)  // cv.coarse
        + chain_flops(n3 * c.coarse_sa_k, {67, 128, 64, 64})                          // coarse.sa
        + chain_flops(n3, {192, 128, 64})                                             // coarse.mask
        + head_flops();                                                               // head.coarse
  }

  // Level 3: refinement cost volume, relay, peephole LSTM, mask, head.
  f.level3 = cost_volume_flops(n3, 128, c.refine_k_query, c.refine_k_self);  // cv.l3
  const bool relay =
      kind == FrameKind::kSteady && options.temporal && options.relay == RelayMode::kLearned;
  if (relay) {
    const double pairs = n3 * c.relay_k;
    f.level3 +=
        2 * (chain_flops(pairs, {67, 64}) + chain_flops(pairs, {64, 64}));  // relay.{cell,hidden}
  }
  f.level3 += 3 * chain_flops(n3, {320, 64})     // lstm.{forget, input, output}
              + chain_flops(n3, {256, 64})       // lstm.candidate
              + chain_flops(n3, {192, 128, 64})  // mask.l3
              + head_flops();                    // head.l3

  // Levels 2, 1, 0: cost volume, set upconv (embedding and mask paths), GRU, mask, head.
  double* per_level[3] = {&f.level0, &f.level1, &f.level2};
  for (int l = 2; l >= 0; --l) {
    const int C = kFeatureWidth[static_cast<std::size_t>(l)];
    const double n = c.levels[static_cast<std::size_t>(l)].points;
    double flops = cost_volume_flops(n, C, c.refine_k_query, c.refine_k_self);  // cv.l{l}
    flops += 2 * (chain_flops(n * c.upconv_k, {67, 128, 64})  // up.l{l}.{embedding,mask}.pair
                  + chain_flops(n, {64 + C, 64}));            // up.l{l}.{embedding,mask}.point
    flops += 3 * chain_flops(n, {128 + C, 64});               // gru.l{l}.{update,reset,candidate}
    flops += chain_flops(n, {192 + C, 128, 64});              // mask.l{l}
    flops += head_flops();                                    // head.l{l}
    *per_level[l] = flops;
  }
  return f;
}

}  // namespace dslo::tools
