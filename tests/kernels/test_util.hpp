#pragma once
// Random inputs for the kernel tests (fixed seeds: every run sees the same data).
#include <cstdint>
#include <random>
#include <vector>

namespace dslo::kernels::test {

/// n points uniform in [-scale, scale]^3, (n, 3).
inline std::vector<float> random_points(int n, std::uint32_t seed, float scale = 10.f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-scale, scale);
  std::vector<float> xyz(3 * static_cast<std::size_t>(n));
  for (auto& v : xyz) v = u(rng);
  return xyz;
}

/// n points drawn with repeats from `distinct` random points: many exact duplicates, as the
/// cyclic sampling of a small frame creates.
inline std::vector<float> points_with_duplicates(int n, int distinct, std::uint32_t seed) {
  const std::vector<float> base = random_points(distinct, seed);
  std::mt19937 rng(seed + 1);
  std::uniform_int_distribution<int> pick(0, distinct - 1);
  std::vector<float> xyz(3 * static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const int j = pick(rng);
    for (int c = 0; c < 3; ++c) xyz[3 * i + c] = base[3 * j + c];
  }
  return xyz;
}

/// Points on an integer grid (shuffled): a storm of exactly equal distances.
inline std::vector<float> grid_points(int side, std::uint32_t seed) {
  std::vector<float> xyz;
  for (int x = 0; x < side; ++x)
    for (int y = 0; y < side; ++y)
      for (int z = 0; z < side; ++z) {
        xyz.push_back(static_cast<float>(x));
        xyz.push_back(static_cast<float>(y));
        xyz.push_back(static_cast<float>(z));
      }
  const int n = side * side * side;
  std::mt19937 rng(seed);
  for (int i = n - 1; i > 0; --i) {
    const int j = std::uniform_int_distribution<int>(0, i)(rng);
    for (int c = 0; c < 3; ++c) std::swap(xyz[3 * i + c], xyz[3 * j + c]);
  }
  return xyz;
}

inline std::vector<float> random_values(std::size_t count, std::uint32_t seed, float scale = 1.f) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.f, scale);
  std::vector<float> v(count);
  for (auto& x : v) x = g(rng);
  return v;
}

}  // namespace dslo::kernels::test
