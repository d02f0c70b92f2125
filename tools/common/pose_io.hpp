#pragma once
// Trajectory files: KITTI (one 3x4 row-major matrix a line) and TUM
// (`timestamp tx ty tz qx qy qz qw`). Poses are 4x4 homogeneous matrices kept exactly as read:
// KITTI ground truth is not perfectly orthonormal, and the KITTI devkit works on the raw matrices.
#include <cstdio>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/StdVector>

namespace dslo::tools {

using Pose = Eigen::Matrix4d;
using PoseList = std::vector<Pose, Eigen::aligned_allocator<Pose>>;

enum class PoseFormat { kKitti, kTum };

/// Parses "kitti" or "tum"; throws dslo::Error otherwise.
PoseFormat parse_pose_format(const std::string& name);

struct Trajectory {
  PoseList poses;                  ///< T_world_cur, one per frame
  std::vector<double> timestamps;  ///< [s]; empty for KITTI files
};

/// Reads a KITTI or TUM file, telling them apart by the field count of the first pose line
/// (12 or 8). Blank lines are skipped; in TUM files '#' starts a comment line.
/// Throws dslo::Error naming the file and line of the first malformed line.
Trajectory read_trajectory(const std::string& path);

/// Writes one pose as a single line (with '\n') in the given format. `timestamp` [s] is used
/// only by TUM. Uses %.9e / %.9f so a round trip keeps ~1e-9 relative precision.
void write_pose_line(std::FILE* out, PoseFormat format, const Pose& T_world_cur, double timestamp);

/// Writes a whole trajectory; throws dslo::Error naming the file when it cannot be written.
void write_trajectory(const std::string& path, PoseFormat format, const PoseList& poses,
                      const std::vector<double>& timestamps = {});

/// poses[first..last] (inclusive) re-expressed in the frame of poses[first], so that a
/// sub-range of a ground-truth file starts at the identity like an odometry estimate does.
/// Throws dslo::Error when the range does not fit.
PoseList rebase(const PoseList& poses, std::size_t first, std::size_t last);

/// Timestamp association of two trajectories (TUM files): for each of `est`'s timestamps, the
/// index of the `gt` timestamp nearest to it, which must be within `max_dt` [s]. `gt` must not
/// go back in time. Throws dslo::Error naming the first estimate timestamp without a match,
/// or two estimates matched to one ground-truth pose (est denser than gt, or max_dt too wide).
std::vector<std::size_t> associate_by_timestamp(const std::vector<double>& est,
                                                const std::vector<double>& gt, double max_dt);

}  // namespace dslo::tools
