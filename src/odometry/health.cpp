#include "odometry/health.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace dslo::health {

bool all_finite(const float* values, std::size_t n) noexcept {
  std::uint32_t bad = 0;
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t bits;
    std::memcpy(&bits, values + i, sizeof bits);
    bad |= static_cast<std::uint32_t>((bits & 0x7f800000u) == 0x7f800000u);  // exponent all ones
  }
  return bad == 0;
}

Spread spread(const float* p, std::size_t n) noexcept {
  float lo[3] = {p[0], p[1], p[2]}, hi[3] = {p[0], p[1], p[2]};
  for (std::size_t i = 1; i < n; ++i)
    for (std::size_t a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], p[3 * i + a]);
      hi[a] = std::max(hi[a], p[3 * i + a]);
    }
  Spread s;
  for (std::size_t a = 0; a < 3; ++a) {
    s.extent = std::max(s.extent, hi[a] - lo[a]);
    s.max_abs = std::max({s.max_abs, std::fabs(lo[a]), std::fabs(hi[a])});
  }
  return s;
}

void DistinctCounter::reserve(std::size_t max_limit) {
  std::size_t size = 16;
  while (size < 2 * max_limit) size *= 2;
  if (slots_.size() < size) slots_.assign(size, Slot{});
}

std::size_t DistinctCounter::count(const float* points, std::size_t n, std::size_t limit) {
  if (limit == 0) return 0;
  if (++stamp_ == 0) {  // the stamp wrapped: clear once every 2^32 frames
    for (Slot& s : slots_) s.stamp = 0;
    stamp_ = 1;
  }
  const std::size_t mask = slots_.size() - 1;
  std::size_t distinct = 0;
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t key[3];
    for (std::size_t a = 0; a < 3; ++a) {
      const float v = points[3 * i + a] == 0.f ? 0.f : points[3 * i + a];  // -0 -> +0
      std::memcpy(&key[a], &v, sizeof v);
    }
    std::uint64_t h = (static_cast<std::uint64_t>(key[0]) * 0x9E3779B97F4A7C15ull) ^
                      (static_cast<std::uint64_t>(key[1]) * 0xC2B2AE3D27D4EB4Full) ^
                      (static_cast<std::uint64_t>(key[2]) * 0x165667B19E3779F9ull);
    h ^= h >> 29;
    for (std::size_t s = static_cast<std::size_t>(h) & mask;; s = (s + 1) & mask) {
      Slot& slot = slots_[s];
      if (slot.stamp != stamp_) {  // empty: a new point
        slot.stamp = stamp_;
        std::memcpy(slot.key, key, sizeof key);
        if (++distinct == limit) return distinct;
        break;
      }
      if (std::memcmp(slot.key, key, sizeof key) == 0) break;  // seen
    }
  }
  return distinct;
}

double rotation_angle(const kernels::Quaternion& q) noexcept {
  const double w = q.w, x = q.x, y = q.y, z = q.z;
  return 2.0 * std::atan2(std::sqrt(x * x + y * y + z * z), std::fabs(w));
}

double translation_norm(const kernels::Pose& pose) noexcept {
  const double x = pose.t[0], y = pose.t[1], z = pose.t[2];
  return std::sqrt(x * x + y * y + z * z);
}

}  // namespace dslo::health
