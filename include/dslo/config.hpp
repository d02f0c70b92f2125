#pragma once
// The two configs of libdslo: ModelConfig is read from the weights file (docs/layer_graph.md,
// "Model config"); OdometryOptions are what a user sets at run time.
#include <array>
#include <cstdint>
#include <string>

namespace dslo {

enum class Grouping { kKnn, kBall };
enum class RelayMode { kLearned, kNearest };

struct LevelConfig {
  int points = 0;  ///< FPS output size
  int k = 0;       ///< neighbours per centroid
  Grouping grouping = Grouping::kKnn;
  float radius = 0.f;  ///< ball query radius [m] (grouping == kBall)
};

struct ModelConfig {
  int num_points = 8192;
  std::uint64_t sample_seed = 0;
  float ground_y_max = 1.1f;  ///< keep camera-frame y <= this [m] (y points down)
  float crop_abs_x = 30.f;    ///< keep |x| < this [m]
  float crop_abs_z = 30.f;    ///< keep |z| < this [m]
  std::array<LevelConfig, 4> levels{};
  int coarse_k_query = 32, coarse_k_self = 4;
  int refine_k_query = 6, refine_k_self = 4;
  int coarse_sa_k = 16;
  int upconv_k = 8;
  int relay_k = 4;
};

/// The paper's ablation switches (docs/network.md, "Switches") and run-time settings.
struct OdometryOptions {
  bool reuse_pyramid =
      true;  ///< off: recompute the reference pyramid every pair (same poses, slower)
  bool sequential_init = true;  ///< off: coarse estimate every pair
  bool temporal = true;         ///< off: no relay, zero LSTM state every pair
  RelayMode relay = RelayMode::kLearned;
  /// OpenMP threads inside push(); 0 = omp_get_max_threads() read once at construction. Passed to
  /// every parallel region as a num_threads clause: no process-wide OpenMP setting is changed.
  /// Results are bit-identical for any value.
  int num_threads = 0;
};

}  // namespace dslo
