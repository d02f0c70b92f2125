#pragma once
// The recurrent units of DSLO (docs/network.md "Level 3" peephole LSTM and "Levels 2, 1, 0" GRU;
// docs/layer_graph.md lstm.*, gru.lL.*), on n points at once, and the motion information relay
// that carries the LSTM state from frame t-1's level-3 points to frame t's. Every state is
// kWidth (64) wide.
#include <cstddef>

#include "kernels/dense.hpp"
#include "kernels/layers/layout.hpp"

namespace dslo::layers {

struct LstmWeights {
  kernels::Dense forget;     ///< sigmoid over [c' (64), E' (64), x]
  kernels::Dense input;      ///< sigmoid over [c', E', x]
  kernels::Dense candidate;  ///< tanh over [E', x]
  kernels::Dense output;     ///< sigmoid over [c (new cell), E', x]
};

std::size_t lstm_workspace_floats(int n, int x_width);

/// Peephole LSTM:  f = sig(L_f[c', E', x]), i = sig(L_i[c', E', x]), c~ = tanh(L_c[E', x]),
/// c = f*c' + i*c~, o = sig(L_o[c, E', x]), E = o * tanh(c).
///   cell, hidden (n, 64) out;  cell_prev, hidden_prev (n, 64);  x (n, x_width)
void lstm(float* cell, float* hidden, const float* cell_prev, const float* hidden_prev,
          const float* x, int x_width, int n, const LstmWeights& w, float* workspace,
          int num_threads);

struct GruWeights {
  kernels::Dense update;     ///< sigmoid over [CE (64), x]
  kernels::Dense reset;      ///< sigmoid over [CE, x]
  kernels::Dense candidate;  ///< tanh over [r * CE, x]
};

std::size_t gru_workspace_floats(int n, int x_width);

/// Gated refinement unit: z = sig(L_z[CE, x]), r = sig(L_r[CE, x]), E~ = tanh(L_E[r*CE, x]),
/// E = (1-z)*CE + z*E~.    out (n, 64); ce (n, 64); x (n, x_width)
/// Threads: one region over fixed blocks of kernels::kRowBlock points (gru_rows each).
void gru(float* out, const float* ce, const float* x, int x_width, int n, const GruWeights& w,
         float* workspace, int num_threads);
/// Serial gru() of rows <= kernels::kRowBlock points (one of gru()'s blocks, for a stage region
/// that runs the GRU block by block); workspace: gru_workspace_floats(rows, x_width).
void gru_rows(float* out, const float* ce, const float* x, int x_width, int rows,
              const GruWeights& w, float* workspace);

struct RelayPathWeights {
  kernels::Mlp mlp;    ///< [64] over [s_k (64), x_k - p_i (3)]
  kernels::Dense out;  ///< Linear 64 -> 64 (no activation: a relayed cell may be negative)
};

std::size_t relay_workspace_floats(int n, int k);

/// Learned relay of one state path: out_i = max_k out(MLP([s_k, x_k - p_i])).
///   out (n, 64); p (n, 3) warped source points; reference: the previous level 3, xyz (m, 3) and
///   the state s (m, 64) as its features; nbr (n, k) indices into the reference. Serial (n is 64).
void relay_learned(float* out, const float* p, int n, const PointSet& reference,
                   const Neighbours& nbr, const RelayPathWeights& w, float* workspace);

/// Nearest relay: out_i = state_ref[nbr[i, 0]], out (n, 64).
void relay_nearest(float* out, int n, const float* state_ref, const Neighbours& nbr);

}  // namespace dslo::layers
