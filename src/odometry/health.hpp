#pragma once
// The per-frame health check of a stream (include/dslo/odometry.hpp, "Frame health"): the tests a
// frame's sampled points, its pyramid and its pose must pass before the pose is returned as ok
// and before the frame may seed the next one. Pure functions and one reusable scratch; nothing
// here allocates per frame.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "kernels/quaternion.hpp"

namespace dslo::health {

/// True when none of the n floats is NaN or infinite (an integer test on the exponent bits, so
/// the loop vectorises).
bool all_finite(const float* values, std::size_t n) noexcept;

/// Spread of a point set: the largest extent of its bounding box along x, y or z, and the largest
/// |coordinate| [m].
struct Spread {
  float extent = 0.f;
  float max_abs = 0.f;
};
/// points (n, 3), n >= 1, finite.
Spread spread(const float* points, std::size_t n) noexcept;

/// Counts distinct points (bitwise equal coordinates, -0 == +0), stopping at a limit: "are there
/// at least `limit` distinct points?" costs about `limit` insertions when there are. Open
/// addressing over a table sized once by reserve(); a generation stamp clears it in O(1).
class DistinctCounter {
 public:
  /// Sizes the table for limits up to `max_limit` (the only allocation).
  void reserve(std::size_t max_limit);
  /// min(distinct points among points (n, 3), limit); limit <= the reserved max_limit.
  std::size_t count(const float* points, std::size_t n, std::size_t limit);

 private:
  struct Slot {
    std::uint32_t stamp = 0;
    std::uint32_t key[3] = {0, 0, 0};
  };
  std::vector<Slot> slots_;  // a power of two, >= 2 x max_limit
  std::uint32_t stamp_ = 0;
};

/// Rotation angle of a unit quaternion [rad], in [0, pi] (the sign of q does not matter).
double rotation_angle(const kernels::Quaternion& q) noexcept;
/// |t| [m].
double translation_norm(const kernels::Pose& pose) noexcept;

}  // namespace dslo::health
