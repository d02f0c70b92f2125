#pragma once
// The two configs of libdslo: ModelConfig is read from the weights file (docs/layer_graph.md,
// "Model config"); OdometryOptions are what a user sets at run time.
#include <array>
#include <cstdint>
#include <string>

#include "dslo/refine.hpp"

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
  /// The sequential initialisation is the previous pair's motion, which assumes the same
  /// interval: when this pair's interval (its timestamps' difference; frames when they do not
  /// increase) differs from that pair's by more than 25 % (a dropped or rejected frame), the
  /// motion is scaled to it (rotation angle and translation times the ratio, the ratio held to
  /// [1/8, 8]). Off: the paper's unscaled initialisation. A regular stream is the same either way.
  bool scale_init = true;
  /// The motion-information relay (docs/network.md, "Motion information relay"): the previous
  /// pair's LSTM state (c, E3) carried to this pair. Off by default: with the shipped model the
  /// relayed state measured worse than none on every world it was checked on but one sequence
  /// (models/MODEL_CARD.md, "The relayed state"): c' = E' = 0 every pair, as for a first pair.
  /// On: the paper's method (the PyTorch reference's default), for weights whose relay helps.
  bool temporal = false;
  RelayMode relay = RelayMode::kLearned;
  /// Test-time mirror averaging (docs/network.md, "Mirror averaging"): the network also runs on
  /// every scan mirrored left-right (camera x -> -x), with its own cached frames, LSTM state and
  /// sequential initialisation, and a frame's pose is the average of its estimate and the
  /// mirrored view's estimate mirrored back (rotations: the geodesic midpoint; translations: the
  /// mean). A bias of the weights towards one side (a yaw or roll drift) cancels; the stream is
  /// then exactly left-right symmetric. Twice the network's time and frame memory. Off: the
  /// paper's single pass.
  bool mirror_average = false;
  /// OpenMP threads inside push(); 0 = omp_get_max_threads() read once at construction. Passed to
  /// every parallel region as a num_threads clause: no process-wide OpenMP setting is changed.
  /// Results are bit-identical for any value.
  int num_threads = 0;

  // The per-frame health check (dslo/odometry.hpp, "Frame health"). A frame that fails it gets
  // its own FrameStatus and the constant-velocity guess, and never seeds the next frame.
  /// [m/s] a pose that translates faster over the frame interval is kImplausibleMotion (100 m/s
  /// = 360 km/h: no road vehicle is that fast). The interval is the timestamps' difference to the
  /// frame the pose is relative to; `frame_interval` a frame when they do not increase.
  double max_speed = 100.0;
  /// [rad/s] a pose that turns faster is kImplausibleMotion (pi rad/s = 180 deg/s: a car at full
  /// lock turns at about 1 rad/s).
  double max_turn_rate = 3.14159265358979;
  /// [s] the interval a frame stands for when the timestamps are equal, absent (all 0) or go
  /// back: the bounds above are then max_speed * frame_interval (10 m) and max_turn_rate *
  /// frame_interval (18 deg) a frame (10 Hz, the KITTI rate).
  double frame_interval = 0.1;
  /// Fewer points surviving preprocessing is kTooFewPoints; fewer distinct points among the
  /// sampled ones than min(min_points, levels[0].points) is kDegenerate (FPS of level 0 would
  /// pick a point twice). 0: the model's levels[0].points.
  int min_points = 0;
  /// [m] sampled points spanning less than this along every axis are kDegenerate.
  double min_extent = 1.0;
  /// [m] a sampled point with a camera-frame coordinate beyond +-this is kDegenerate (no LiDAR
  /// return is that far; the crop bounds only x and z, and a 1e37 passes y <= ground_y_max).
  double max_coordinate = 1000.0;
  /// After this many pairs in a row failed against one reference frame, the last of them
  /// becomes the reference (the stream restarts from it; the global pose goes on from the
  /// guess), so that a reference the world no longer matches cannot stall the stream. >= 1.
  int max_rejections = 3;

  /// Scan-to-map refinement after the network (dslo/refine.hpp, docs/refinement.md): off by
  /// default, so that Odometry runs the paper's method unless asked.
  RefineOptions refine;
};

}  // namespace dslo
