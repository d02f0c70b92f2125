#pragma once
// A narrow MLP and the max over each group of its rows, in one pass: the pair MLP of a set
// abstraction (kernels/layers/set_abstraction.cpp) for the pyramid's narrow levels (widths
// [8, 8, 16], [16, 16, 32], [32, 32, 64] at levels 0-2).
//
// Why its own kernel and not kernels::mlp + max_over_neighbours: at these widths a general
// product runs at a fraction of the machine's rate and every layer is a separate pass over
// memory (the product, then the bias and ReLU, then the next layer, then the max): the level-0
// MLP over 65 536 pair rows took 3.4 ms at 1 thread for 31 MFLOP (bench/PROFILE.md section 15).
// Here a tile of rows goes through every layer while it is in L1, the bias and ReLU ride in
// the accumulators, and the max is taken from the last layer's tile.
//
// Rounding: y = b + sum_i x_i w_i with fused multiply-adds in input order, per row; a fixed
// order, so results are deterministic and independent of the thread count; they differ from
// kernels::mlp's (libxsmm's or Eigen's order) by rounding only.
#include "kernels/dense.hpp"

namespace dslo::kernels {

/// Widest layer narrow_mlp_max() takes (outputs and the first layer's input) [floats].
constexpr int kNarrowMaxWidth = 64;
/// Most weights of all its layers together [floats] (W^T of a layer without a bound weight_t is
/// copied to the stack).
constexpr int kNarrowMaxWeights = 8192;

/// Whether narrow_mlp_max() takes this MLP: 1 to Mlp::kMaxLayers layers, each with a bias,
/// every output width a multiple of 8 up to kNarrowMaxWidth, the input at most
/// kNarrowMaxWidth wide, at most kNarrowMaxWeights weights in all.
bool narrow_mlp_fits(const Mlp& mlp);
/// Whether narrow_mlp_max() is vectorised in this build (AVX2 and FMA): where it is not, it
/// still computes the same formula, in plain loops, and callers keep kernels::mlp.
bool narrow_mlp_vectorised();

/// Serial. out[g, 0:mlp.out()] = max over j < k of MLP(x[g * k + j, 0:mlp.in()]) for g < groups,
/// ReLU after every layer (the set abstraction's pooled features).
///   out (groups, ld_out), x (groups * k, ld_x); k >= 1.
/// std::invalid_argument when !narrow_mlp_fits(mlp). Allocates nothing; uses ~48 KiB of the
/// calling thread's stack (room for W^T of every layer, used for layers without weight_t, and
/// two tiles of 32 rows x kNarrowMaxWidth).
void narrow_mlp_max(float* out, int ld_out, const float* x, int ld_x, int groups, int k,
                    const Mlp& mlp);

}  // namespace dslo::kernels
