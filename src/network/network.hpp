#pragma once
// The DSLO forward pass (docs/network.md), split the way the stream uses it:
//   build_pyramid()  one frame's point feature pyramid and its own neighbourhoods, and, when
//                    asked (Level3Job), level 3 of its pair beside those neighbourhoods;
//   run_pair()       one pair (S = frame t, R = frame t-1): coarse estimate or a given initial
//                    pose, level-3 refinement with relay and LSTM, gated refinement of levels
//                    2, 1, 0, the five pose heads;
//   run_levels()     levels 2, 1, 0 of a pair whose level 3 a Level3Job ran.
// Both work only in caller-owned buffers (FramePyramid, PairState, Workspace), allocated once.
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "dslo/config.hpp"
#include "kernels/quaternion.hpp"
#include "network/frame.hpp"
#include "network/layer_graph.hpp"

namespace dslo::network {

/// Optional inspection hook (parity tests): called with a stage's canonical trace name (the keys
/// of dslo_ref's trace dict, e.g. "cv.l2", "pyramid.l0.features") and its data, row-major, either
/// floats or int32 indices (the other pointer is null). Never set in production: when empty, the
/// forward does not even build the names.
using Tap = std::function<void(const std::string& name, const float* values,
                               const std::int32_t* indices, int rows, int cols)>;

/// The LSTM state (c, E3) of a pair, on its source's level-3 points (the next pair's reference).
struct PairState {
  std::vector<float> cell;    ///< (n_3, 64) c
  std::vector<float> hidden;  ///< (n_3, 64) E3
  bool valid = false;

  void allocate(const ModelConfig& config);
};

/// Every intermediate buffer of one stream's forward pass, sized once (allocate()).
struct Workspace {
  int num_threads = 1;
  std::vector<std::int32_t>
      nbr_query;  ///< (max(n_l * refine k_q, n_2 * coarse k_q)) CV step-1 neighbours
  std::vector<std::int32_t> relay_nbr;  ///< (n_3, relay_k) relay neighbours in R_3
  std::vector<float> warped;            ///< (n_0, 3) warped source points of the current level [m]
  std::vector<float> cv_out;            ///< (n_0, 64) RE_l (or CV2 for the coarse estimate)
  std::vector<float> cv_embedding;      ///< (n_0, 64) e_i of the current cost volume (taps only)
  std::vector<float> coarse_embedding;  ///< (n_3, 64) E_c
  std::vector<float> coarse_mask;       ///< (n_3, 64) M_c
  std::vector<float> x;                 ///< (n_l, 64 + C_l) x = [RE_l, F_l], largest level
  std::vector<float> relay_cell;        ///< (n_3, 64) c'
  std::vector<float> relay_hidden;      ///< (n_3, 64) E'
  std::array<std::vector<float>, 4> embedding;  ///< (n_l, 64) E_l (E3 = LSTM hidden)
  std::array<std::vector<float>, 4> mask;       ///< (n_l, 64) M_l
  std::vector<float> up_embedding;              ///< (n_0, 64) CE
  std::vector<float> up_mask;                   ///< (n_0, 64) CM
  std::vector<float> mask_in;  ///< (n_l, mask input width) the largest mask input concatenation
  std::vector<float> arena;    ///< scratch of the layer kernels, max over all calls

  /// Sizes every buffer for `config` and the widths of the bound `weights`.
  void allocate(const ModelConfig& config, const NetworkWeights& weights, int num_threads);
};

/// Per-stage wall time of one pair [ms].
struct PairTimings {
  double coarse = 0, level3 = 0, level2 = 0, level1 = 0, level0 = 0;
};

/// Level 3 of a pair (docs/network.md "Level 3") from a given initial pose, run by
/// build_pyramid() while it builds the pair's source: on one thread of the pyramid's region,
/// while the other threads search the source's neighbour tables of levels 0-2, which level 3
/// does not read (it needs the source's levels, its level-3 self neighbours and the reference).
/// The same results as run_pair() with `init`, bit for bit (every stage is thread-count
/// independent). The caller fills the inputs; build_pyramid() the outputs.
struct Level3Job {
  const FramePyramid* reference = nullptr;  ///< R, built (the previous frame's pyramid)
  kernels::Pose init;                       ///< (q0, t0): sequential initialisation
  const PairState* state_in = nullptr;      ///< as run_pair()'s
  RelayMode relay = RelayMode::kLearned;
  PairState* state_out = nullptr;  ///< written: the LSTM state for the next pair
  kernels::Pose pose;              ///< out: the level-3 pose of S in R
  double ms = 0;                   ///< out: wall time of the job [ms], inside the pyramid's
};

/// Builds `frame`'s pyramid from frame.points (already filled: (N, 3) camera-frame points).
/// With `source_neighbourhoods` the frame's own neighbour tables for its pair as the source are
/// also found (self neighbours, upconv neighbours, coarse groups), and `level3`, when not null,
/// runs beside them (`frame` is its source; it needs `source_neighbourhoods`, else
/// std::invalid_argument).
void build_pyramid(FramePyramid& frame, const NetworkWeights& weights, const ModelConfig& config,
                   bool source_neighbourhoods, Workspace& ws, const Tap* tap,
                   Level3Job* level3 = nullptr);

/// One pair. `init` null: run the coarse estimate (docs/network.md "Initial pose"); else (q0, t0).
/// `state_in` null or invalid: c' = E' = 0. Writes the LSTM state for the next pair into
/// `state_out` and returns the level-0 pose of S in R.
kernels::Pose run_pair(const FramePyramid& source, const FramePyramid& reference,
                       const kernels::Pose* init, const PairState* state_in, RelayMode relay,
                       const NetworkWeights& weights, const ModelConfig& config,
                       PairState& state_out, Workspace& ws, PairTimings& timings, const Tap* tap);

/// Levels 2, 1, 0 of a pair from its level-3 pose (a Level3Job's): the rest of run_pair(), the
/// same results. Fills timings.level2-0 and returns the level-0 pose of S in R.
kernels::Pose run_levels(const FramePyramid& source, const FramePyramid& reference,
                         const kernels::Pose& pose_level3, const NetworkWeights& weights,
                         const ModelConfig& config, Workspace& ws, PairTimings& timings,
                         const Tap* tap);

}  // namespace dslo::network
