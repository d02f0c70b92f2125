// Compiled with -ffp-contract=off (src/CMakeLists.txt): see preprocess.hpp.
#include "network/preprocess.hpp"

#include <cmath>
#include <utility>

namespace dslo::network {

void PreprocessScratch::reserve(std::size_t count) {
  // A scanner's return count varies by a few percent from scan to scan: growing to 1.25 x the
  // largest scan seen means a stream allocates here on its first frame only.
  if (survivors.size() >= count) return;
  const std::size_t capacity = count + count / 4;
  cam.resize(3 * capacity);
  survivors.resize(capacity);
}

std::size_t preprocess(float* points_cam, const float* points, std::size_t count,
                       std::size_t stride, const float* T, const ModelConfig& config,
                       std::uint64_t frame_index, PreprocessScratch& scratch) {
  scratch.reserve(count);
  // Steps 1-3: finite check on the sensor point, transform y_r = ((T_r0 x + T_r1 y) + T_r2 z) +
  // T_r3, then ground and crop filters in the order of decision 1. Survivors keep their input
  // order.
  std::size_t kept = 0;
  for (std::size_t i = 0; i < count; ++i) {
    const float* v = points + i * stride;
    if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2])) continue;
    float* c = scratch.cam.data() + 3 * kept;
    for (int r = 0; r < 3; ++r)
      c[r] = ((T[4 * r + 0] * v[0] + T[4 * r + 1] * v[1]) + T[4 * r + 2] * v[2]) + T[4 * r + 3];
    if (!(c[1] <= config.ground_y_max)) continue;
    if (!(std::fabs(c[0]) < config.crop_abs_x)) continue;
    if (!(std::fabs(c[2]) < config.crop_abs_z)) continue;
    scratch.survivors[kept] =
        static_cast<std::int32_t>(kept);  // index into the compacted cam buffer
    ++kept;
  }
  if (kept == 0) return 0;

  // Step 4: Fisher-Yates over the survivors, seeded with sample_seed * 2^32 + frame_index.
  std::int32_t* perm = scratch.survivors.data();
  SplitMix64 rng(config.sample_seed * (std::uint64_t{1} << 32) + frame_index);
  for (std::size_t i = kept - 1; i >= 1; --i) {
    const std::size_t j = static_cast<std::size_t>(rng.next() % (i + 1));
    std::swap(perm[i], perm[j]);
  }
  // The first N in shuffled order; when kept < N, cyclically: perm[k % kept].
  const auto n_out = static_cast<std::size_t>(config.num_points);
  for (std::size_t k = 0; k < n_out; ++k) {
    const float* c = scratch.cam.data() + 3 * static_cast<std::size_t>(perm[k % kept]);
    points_cam[3 * k + 0] = c[0];
    points_cam[3 * k + 1] = c[1];
    points_cam[3 * k + 2] = c[2];
  }
  return kept;
}

}  // namespace dslo::network
