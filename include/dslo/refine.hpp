#pragma once
// Scan-to-map refinement (docs/refinement.md): after the network, each scan is registered to a
// local map of the recent registered scans, starting from the network's pose (the motion prior).
// These are its settings and the per-frame verdict; dslo::OdometryOptions holds one RefineOptions.
namespace dslo {

/// Where the refinement's motion prior comes from.
enum class RefinePrior {
  kNetwork,           ///< the network's pose of the pair (the default)
  kConstantVelocity,  ///< the previous frame's refined motion; the network is not run at all
};

/// What the refinement did with one frame.
enum class RefineStatus {
  kOff,              ///< refinement not enabled (or the frame never reached it)
  kApplied,          ///< registered: the pose is the refined one, the scan joined the map
  kMapStarted,       ///< first frame (or after a reset): the scan starts the map, pose = prior
  kMapRestarted,     ///< too many fallbacks in a row: the map was cleared and restarted from
                     ///< this scan at the prior's pose
  kTooFewPoints,     ///< fallback: too few points after downsampling
  kTooFewMatches,    ///< fallback: too few scan points found a map voxel
  kDegenerate,       ///< fallback: ill-conditioned normal equations (tunnel, empty highway)
  kNotConverged,     ///< fallback: the iteration limit was reached with the update still large
  kLargeCorrection,  ///< fallback: the registration moved the prior further than allowed
  kFewInliers,       ///< fallback: far fewer points on their planes than in the recent frames
                     ///< (a wrong minimum that passes the other checks)
  kNonFinite,        ///< fallback: a non-finite prior or solution
};
const char* to_string(RefineStatus s) noexcept;
/// True where the pose is the prior's (a fallback): the map was not changed by the frame.
[[nodiscard]] constexpr bool is_fallback(RefineStatus s) noexcept {
  return s != RefineStatus::kOff && s != RefineStatus::kApplied && s != RefineStatus::kMapStarted &&
         s != RefineStatus::kMapRestarted;
}

/// What the refinement did with one frame (dslo::FrameResult::refine).
struct RefineReport {
  RefineStatus status = RefineStatus::kOff;
  /// The pose started from constant velocity: the prior chosen, a retry that passed where the
  /// network's pose failed, or a fallback whose network pose departed from the recent motion.
  bool constant_velocity = false;
  int scan_points = 0;    ///< after downsampling at scan_voxel
  int source_points = 0;  ///< registered
  int matched = 0;        ///< source points matched to a map plane at the last iteration
  int inliers = 0;        ///< of them within 5 cm of their plane at the result
  int iterations = 0;     ///< Gauss-Newton steps over every attempt
  double condition = 0;   ///< of the normal equations (see min_condition)
  double threshold = 0;   ///< [m] the correspondence threshold used
  /// [m] the correction's translation and [rad] rotation: what registration changed in the
  /// prior's pose (0 for a fallback)
  double correction = 0, correction_angle = 0;
  int map_voxels = 0;  ///< after the frame
  /// The scan was de-skewed (RefineOptions::deskew, and deskew_auto's choice once made).
  bool deskewed = false;
  /// Applied from a start the yaw search turned (RefineOptions::yaw_search_steps).
  bool yaw_searched = false;
};

/// The refinement's settings. Lengths in metres, angles in radians, in the sensor frame.
struct RefineOptions {
  bool enabled = false;  ///< off: Odometry runs the paper's method alone
  RefinePrior prior = RefinePrior::kNetwork;
  /// The network's next pair starts from the refined relative pose (its sequential
  /// initialisation) instead of its own: see docs/refinement.md for the measurement.
  bool seed_network = false;

  // Input and downsampling.
  double min_range = 2.0;     ///< points closer than this to the sensor are dropped (ego car)
  double max_range = 100.0;   ///< and farther than this
  double scan_voxel = 0.5;    ///< voxel edge of the downsampled scan: what joins the map
  double source_voxel = 1.0;  ///< the scan points registered: scan_voxel's points on this grid
                              ///< (<= scan_voxel: all of them)

  // De-skewing: the scan as one instant, by the prior's motion (a spinning sensor; each point's
  // time from its azimuth, since KITTI's scans carry none).
  bool deskew = true;
  /// With deskew on: decide from the data whether the scans need it. The first moving frames
  /// are registered both de-skewed and as they are (twice the refinement's time, a second map),
  /// and the one whose points lie better on the map's planes goes on alone: scans that are
  /// instantaneous already (simulated, or motion-compensated) are then not de-skewed.
  /// `RefineReport::deskewed` says what was chosen; docs/refinement.md has the measurements.
  bool deskew_auto = true;
  int deskew_trial_frames = 20;       ///< moving frames compared before deciding
  double deskew_trial_motion = 0.5;   ///< [m] a revolution's motion that makes a frame moving
  int deskew_trial_max_frames = 600;  ///< without enough moving frames: de-skew stays on
  double scan_period = 0.1;           ///< [s] one revolution (10 Hz)
  bool clockwise = true;  ///< sensor spin seen from above (z up); Velodynes spin clockwise
  /// The azimuth [rad] the frame's timestamp and pose refer to (0: forward, where KITTI's
  /// cameras trigger); the scan starts and ends half a revolution from it.
  double reference_azimuth = 0.0;

  // The map: Gaussian voxels of the registered scans, bounded in extent and in voxels.
  double map_voxel = 1.0;            ///< voxel edge
  double map_radius = 100.0;         ///< voxels farther than this from the sensor are dropped
  int map_capacity = 1 << 17;        ///< most voxels; the memory is allocated once (~20 MB)
  int max_points_per_voxel = 20;     ///< a full voxel takes no more points
  int min_points_per_voxel = 4;      ///< a voxel with fewer points is not matched
  double plane_noise = 0.03;         ///< floor of a voxel's standard deviation across its plane
  double min_plane_spread = 0.1;     ///< a voxel narrower than this in two directions: no plane
  double max_plane_thickness = 0.1;  ///< nor one whose thickness / width (variances) exceeds this

  // Registration: robust Gauss-Newton from the prior, point to voxel plane.
  int max_iterations = 20;
  double rotation_eps = 1e-4;     ///< converged when an update turns less than this
  double translation_eps = 1e-3;  ///< and moves less than this
  /// The correspondence threshold adapts to how well the prior has been predicting: 3 sigma of
  /// its recent corrections (as displacements at `reference_range`), within these bounds.
  double initial_threshold = 1.0, min_threshold = 0.1, max_threshold = 2.0;
  double reference_range = 30.0;
  double threshold_window = 20;  ///< frames: the corrections' exponential memory

  // Faults: a frame that fails one of these keeps the prior's pose and leaves the map as it was.
  int min_points = 100;          ///< downsampled scan points, else kTooFewPoints
  double min_match_ratio = 0.1;  ///< matched / registered points, else kTooFewMatches
  /// Smallest over largest eigenvalue of the normal equations (rotation scaled by the matches'
  /// RMS range), else kDegenerate.
  /// (On simulated KITTI 07-10 every frame is above 3e-3; a tunnel is at 1e-4 to 2e-3: noisy
  /// normals give its axis a little information. docs/refinement.md.)
  double min_condition = 2.5e-3;
  double max_correction = 2.0;        ///< [m] correction translation, else kLargeCorrection
  double max_correction_angle = 0.1;  ///< [rad] correction rotation (5.7 deg), else too
  /// Points within 5 cm of their plane over the registered points, at least this fraction of
  /// its mean over the recent applied frames (exponential over threshold_window frames, after
  /// min_inlier_history of them since the map started), else kFewInliers. Off (0) by default: a
  /// scene that changes abruptly has few inliers in a right registration too (simulated 08: at
  /// 0.5 it refused one, the map restarted, RTE 0.015 -> 0.074 % from constant velocity); the
  /// yaw search below compares starts by their inliers instead of refusing.
  double min_inlier_ratio = 0.0;
  int min_inlier_history = 3;
  /// When every start fails for a reason a start explains (too few matches or inliers, not
  /// converged, too large a correction), the first start turned about the sensor's z axis by
  /// +-1 .. yaw_search_steps times yaw_search_step [rad] is registered at the widest threshold
  /// and the best that passes every check taken (RefineReport::yaw_searched). 0 steps: off; at
  /// most 8.
  int yaw_search_steps = 3;
  double yaw_search_step = 0.026;  ///< 1.5 deg
  /// The search also runs when a registration passed with fewer inliers than this fraction of
  /// their recent mean (a wrong minimum may keep most of them on the ground); a turned start then
  /// replaces it only with more than prefer_inliers times its inliers.
  double search_inlier_ratio = 0.85;
  int max_fallbacks = 3;  ///< in a row, then kMapRestarted
  /// When the prior and constant velocity differ by more than the threshold and both register,
  /// the one whose correction stayed within the threshold is taken; when both or neither did,
  /// the second start (constant velocity; the prior, when it was implausible and went second)
  /// only if it has more than this many times the first's inliers (points within 5 cm of their
  /// plane).
  double prefer_inliers = 1.1;
  /// The prior departs from constant velocity by more than these over the interval (0.5 a dt^2;
  /// at 10 Hz 0.1 m and 2.9 deg): it is implausible, constant velocity is the first start and a
  /// fallback's pose. A fallback takes constant velocity too when the two differ by more than
  /// their recent errors allow (3 sigma: the threshold and constant velocity's own, tracked on
  /// the applied frames; docs/refinement.md, "Faults").
  double max_acceleration = 20.0;          ///< [m/s^2]
  double max_angular_acceleration = 10.0;  ///< [rad/s^2]
};

}  // namespace dslo
