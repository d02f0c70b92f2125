#pragma once
// The recurrent units of DSLO (network.md "Level 3" peephole LSTM and "Levels 2, 1, 0" GRU;
// docs/layer_graph.md lstm.*, gru.lL.*), on n points at once, and the motion information relay
// that carries the LSTM state from frame t-1's level-3 points to frame t's.
#include <cstddef>
#include <cstdint>

#include "kernels/layers/dense.hpp"

namespace dslo::layers {

constexpr int kStateWidth = 64;  ///< hidden width of the LSTM and GRU

struct LstmWeights {
  Dense forget;     ///< sigmoid over [c' (64), E' (64), x]
  Dense input;      ///< sigmoid over [c', E', x]
  Dense candidate;  ///< tanh over [E', x]
  Dense output;     ///< sigmoid over [c (new cell), E', x]
};

std::size_t lstm_workspace_floats(int n, int x_width);

/// Peephole LSTM:  f = sig(L_f[c', E', x]), i = sig(L_i[c', E', x]), c~ = tanh(L_c[E', x]),
/// c = f*c' + i*c~, o = sig(L_o[c, E', x]), E = o * tanh(c).
///   cell, hidden (n, 64) out;  cell_prev, hidden_prev (n, 64);  x (n, x_width)
void lstm(float* cell, float* hidden, const float* cell_prev, const float* hidden_prev, const float* x, int x_width,
          int n, const LstmWeights& w, float* workspace, int num_threads);

struct GruWeights {
  Dense update;     ///< sigmoid over [CE (64), x]
  Dense reset;      ///< sigmoid over [CE, x]
  Dense candidate;  ///< tanh over [r * CE, x]
};

std::size_t gru_workspace_floats(int n, int x_width);

/// Gated refinement unit: z = sig(L_z[CE, x]), r = sig(L_r[CE, x]), E~ = tanh(L_E[r*CE, x]),
/// E = (1-z)*CE + z*E~.    out (n, 64); ce (n, 64); x (n, x_width)
void gru(float* out, const float* ce, const float* x, int x_width, int n, const GruWeights& w, float* workspace,
         int num_threads);

struct RelayPathWeights {
  Mlp mlp;     ///< [64] over [s_k (64), x_k - p_i (3)]
  Dense out;   ///< Linear 64 -> 64 (no activation: a relayed cell may be negative)
};

std::size_t relay_workspace_floats(int n, int k);

/// Learned relay of one state path: out_i = max_k out(MLP([s_k, x_k - p_i])).
///   out (n, 64); p (n, 3) warped source points; xyz_ref (m, 3) and state_ref (m, 64) of the
///   reference level 3; nbr (n, k) int32 indices into the reference. Serial (n is 64).
void relay_learned(float* out, const float* p, int n, const float* xyz_ref, const float* state_ref,
                   const std::int32_t* nbr, int k, const RelayPathWeights& w, float* workspace);

/// Nearest relay: out_i = state_ref[nbr[i, 0]].
void relay_nearest(float* out, int n, const float* state_ref, const std::int32_t* nbr, int k);

}  // namespace dslo::layers
