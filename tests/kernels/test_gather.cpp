// Gathers and pair inputs against naive loops, exactly, including strided outputs (a column
// slice of a wider array: the columns outside the slice must stay untouched).
// Compiled with -ffp-contract=off (CMakeLists.txt): the naive |q - p| below rounds like the
// kernel's sqrt((vx*vx + vy*vy) + vz*vz).
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "kernels/gather.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

constexpr float kUntouched = -12345.f;

std::size_t u(int v) { return static_cast<std::size_t>(v); }

// Every element of `out` outside columns [first, first + cols) of its rows of width ld is intact.
void check_untouched(const std::vector<float>& out, int ld, int first, int cols) {
  std::size_t changed = 0;
  for (std::size_t e = 0; e < out.size(); ++e) {
    const int col = static_cast<int>(e % u(ld));
    if ((col < first || col >= first + cols) && out[e] != kUntouched) ++changed;
  }
  CHECK(changed == 0);
}

}  // namespace

TEST_CASE("gather_rows copies the indexed rows into a strided output") {
  const auto [n, c, count, ld, first] =
      GENERATE(table<int, int, int, int, int>({{50, 7, 333, 7, 0},
                                               {50, 7, 333, 12, 3},
                                               {1, 3, 5, 3, 0},
                                               {8192, 3, 2048, 3, 0},
                                               {200, 64, 1000, 131, 67}}));
  const auto src = k::test::random_values(u(n) * u(c), 1u);
  const auto idx = k::test::random_indices(u(count), n, 2u);
  std::vector<float> out(u(count) * u(ld), kUntouched);
  k::gather_rows(out.data() + first, ld, src.data(), c, idx.data(), count);
  std::size_t wrong = 0;
  for (int r = 0; r < count; ++r)
    for (int ch = 0; ch < c; ++ch)
      wrong += out[u(r) * u(ld) + u(first + ch)] != src[u(idx[u(r)]) * u(c) + u(ch)];
  CHECK(wrong == 0);
  check_untouched(out, ld, first, c);
}

TEST_CASE("gather_rows with count 0 or c 0 writes nothing") {
  const std::vector<float> src = {1, 2, 3};
  const std::vector<k::Index> idx = {0};
  std::vector<float> out(3, kUntouched);
  k::gather_rows(out.data(), 3, src.data(), 3, idx.data(), 0);
  k::gather_rows(out.data(), 3, src.data(), 0, idx.data(), 1);
  CHECK(out == std::vector<float>(3, kUntouched));
}

TEST_CASE("copy_rows copies a block between strided arrays") {
  const auto [rows, cols, ld_src, ld_out, first] = GENERATE(table<int, int, int, int, int>(
      {{10, 5, 5, 5, 0}, {300, 16, 40, 144, 64}, {7, 1, 3, 9, 8}, {1, 64, 64, 192, 128}}));
  const auto src = k::test::random_values(u(rows) * u(ld_src), 3u);
  std::vector<float> out(u(rows) * u(ld_out), kUntouched);
  k::copy_rows(out.data() + first, ld_out, src.data(), ld_src, rows, cols);
  std::size_t wrong = 0;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      wrong += out[u(r) * u(ld_out) + u(first + c)] != src[u(r) * u(ld_src) + u(c)];
  CHECK(wrong == 0);
  check_untouched(out, ld_out, first, cols);
}

TEST_CASE("relative_xyz gives x_j - x_c per pair, exactly, into a strided output") {
  const auto [n, m, kk, ld, first] = GENERATE(table<int, int, int, int, int>(
      {{40, 9, 5, 3, 0}, {40, 9, 5, 19, 0}, {300, 64, 16, 67, 64}, {1, 1, 1, 3, 0}}));
  const auto xyz = k::test::random_points(n, 4u);
  const auto centres = k::test::random_points(m, 5u);
  const auto idx = k::test::random_indices(u(m) * u(kk), n, 6u);
  std::vector<float> out(u(m) * u(kk) * u(ld), kUntouched);
  k::relative_xyz(out.data() + first, ld, xyz.data(), idx.data(), centres.data(), m, kk);
  std::size_t wrong = 0;
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < kk; ++j) {
      const std::size_t r = u(i) * u(kk) + u(j), nb = u(idx[r]);
      for (std::size_t c = 0; c < 3; ++c)
        wrong += out[r * u(ld) + u(first) + c] != xyz[3 * nb + c] - centres[3 * u(i) + c];
    }
  CHECK(wrong == 0);
  check_untouched(out, ld, first, 3);
}

TEST_CASE("pair_geometry follows the layer graph's G_ij exactly") {
  const auto [n, m, kk] =
      GENERATE(table<int, int, int>({{40, 9, 5}, {2048, 2048, 6}, {64, 64, 4}, {1, 1, 1}}));
  const auto q = k::test::scan_points(n, 7u);
  const auto p = k::test::scan_points(m, 8u);
  auto idx = k::test::random_indices(u(m) * u(kk), n, 9u);
  std::vector<float> geo(u(m) * u(kk) * 10, kUntouched);
  k::pair_geometry(geo.data(), p.data(), q.data(), idx.data(), m, kk);
  std::size_t wrong = 0;
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < kk; ++j) {
      const std::size_t r = u(i) * u(kk) + u(j), nb = u(idx[r]);
      const float* pi = &p[3 * u(i)];
      const float* qj = &q[3 * nb];
      const float vx = qj[0] - pi[0], vy = qj[1] - pi[1], vz = qj[2] - pi[2];
      const float want[10] = {pi[0], pi[1], pi[2], qj[0], qj[1],
                              qj[2], vx,    vy,    vz,    std::sqrt((vx * vx + vy * vy) + vz * vz)};
      for (std::size_t c = 0; c < 10; ++c) wrong += !(geo[10 * r + c] == want[c]);
    }
  CHECK(wrong == 0);
}

TEST_CASE("pair_geometry of a point with itself has a zero distance (no epsilon)") {
  const std::vector<float> p = {1.5f, -2.f, 3.25f};
  const std::vector<k::Index> idx = {0};
  std::vector<float> geo(10);
  k::pair_geometry(geo.data(), p.data(), p.data(), idx.data(), 1, 1);
  CHECK(geo == std::vector<float>{1.5f, -2.f, 3.25f, 1.5f, -2.f, 3.25f, 0.f, 0.f, 0.f, 0.f});
}
