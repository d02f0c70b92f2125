#pragma once
// Random inputs and comparisons for the kernel tests (fixed seeds: every run sees the same data).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "kernels/types.hpp"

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

/// n points of a LiDAR-like scan volume: uniform over 60 m x 3 m x 60 m (the default crop,
/// y up to the ground filter), the shape of the engine's sets.
inline std::vector<float> scan_points(int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> xz(-30.f, 30.f), y(-2.f, 1.1f);
  std::vector<float> p(3 * static_cast<std::size_t>(n));
  for (std::size_t i = 0; i < static_cast<std::size_t>(n); ++i) {
    p[3 * i] = xz(rng);
    p[3 * i + 1] = y(rng);
    p[3 * i + 2] = xz(rng);
  }
  return p;
}

/// count indices uniform in [0, n).
inline std::vector<Index> random_indices(std::size_t count, int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> u(0, n - 1);
  std::vector<Index> idx(count);
  for (auto& i : idx) i = u(rng);
  return idx;
}

/// max_i |a_i - b_i| / (1 + |b_i|): the error measure of the float-vs-reference checks.
/// W^T (in, out) row-major of W (out, ld) row-major, columns [0, in): what the network binds as
/// Dense::weight_t, the libxsmm product's operand (a Eigen build ignores it).
inline std::vector<float> transposed(const std::vector<float>& w, int out, int in, int ld = 0) {
  const auto o_n = static_cast<std::size_t>(out), i_n = static_cast<std::size_t>(in);
  const auto stride = static_cast<std::size_t>(ld > 0 ? ld : in);
  std::vector<float> t(o_n * i_n);
  for (std::size_t o = 0; o < o_n; ++o)
    for (std::size_t i = 0; i < i_n; ++i) t[i * o_n + o] = w[o * stride + i];
  return t;
}

inline double max_rel_error(const std::vector<float>& a, const std::vector<float>& b) {
  double worst = a.size() == b.size() ? 0.0 : std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    const double d = std::fabs(static_cast<double>(a[i]) - static_cast<double>(b[i])) /
                     (1.0 + std::fabs(static_cast<double>(b[i])));
    worst = std::isnan(d) ? std::numeric_limits<double>::infinity() : std::max(worst, d);
  }
  return worst;
}

}  // namespace dslo::kernels::test
