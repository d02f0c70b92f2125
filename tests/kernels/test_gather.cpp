// Gathers, relative coordinates, pair geometry and the concatenated pair input.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "kernels/gather.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

std::vector<k::Index> random_indices(int count, int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> u(0, n - 1);
  std::vector<k::Index> idx(static_cast<std::size_t>(count));
  for (auto& i : idx) i = u(rng);
  return idx;
}

}  // namespace

TEST_CASE("gather_rows copies the indexed rows") {
  const int n = 50, C = 7, count = 333;
  const auto src = k::test::random_values(static_cast<std::size_t>(n) * C, 1u);
  const auto idx = random_indices(count, n, 2u);
  for (const int threads : {1, 2}) {
    std::vector<float> out(static_cast<std::size_t>(count) * C, -1.f);
    k::gather_rows(out.data(), src.data(), C, idx.data(), count, threads);
    for (int r = 0; r < count; ++r)
      for (int c = 0; c < C; ++c) CHECK(out[r * C + c] == src[idx[r] * C + c]);
  }
}

TEST_CASE("relative_xyz and pair_geometry follow the layer graph") {
  const int n = 40, m = 9, kk = 5;
  const auto q = k::test::random_points(n, 3u);
  const auto p = k::test::random_points(m, 4u);
  const auto idx = random_indices(m * kk, n, 5u);
  std::vector<float> rel(static_cast<std::size_t>(m) * kk * 3), geo(static_cast<std::size_t>(m) * kk * 10);
  k::relative_xyz(rel.data(), q.data(), idx.data(), p.data(), m, kk);
  k::pair_geometry(geo.data(), p.data(), q.data(), idx.data(), m, kk);
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < kk; ++j) {
      const int r = i * kk + j, nb = idx[r];
      double d2 = 0.0;
      for (int c = 0; c < 3; ++c) {
        const float v = q[3 * nb + c] - p[3 * i + c];
        CHECK(rel[3 * r + c] == v);
        CHECK(geo[10 * r + c] == p[3 * i + c]);
        CHECK(geo[10 * r + 3 + c] == q[3 * nb + c]);
        CHECK(geo[10 * r + 6 + c] == v);
        d2 += static_cast<double>(v) * static_cast<double>(v);
      }
      CHECK(geo[10 * r + 9] == Approx(std::sqrt(d2)).epsilon(1e-6));
    }
  }
}

TEST_CASE("concat_pair_input places every part at its columns and zeroes the gaps") {
  const int m = 6, kk = 3, n = 10;
  const auto per_query = k::test::random_values(static_cast<std::size_t>(m) * 4, 6u);
  const auto per_neighbour = k::test::random_values(static_cast<std::size_t>(n) * 5, 7u);  // slice of 3 used
  const auto per_pair = k::test::random_values(static_cast<std::size_t>(m) * kk * 2, 8u);
  const auto idx = random_indices(m * kk, n, 9u);
  const k::InputPart parts[] = {
      {k::PartSource::kPerPair, per_pair.data(), 2, 0, 0},
      {k::PartSource::kPerQuery, per_query.data(), 4, 2, 0},
      {k::PartSource::kPerNeighbour, per_neighbour.data() + 1, 3, 8, 5},  // columns 6, 7 empty
  };
  const int width = 11;
  std::vector<float> out(static_cast<std::size_t>(m) * kk * width, -1.f);
  k::concat_pair_input(out.data(), width, parts, 3, idx.data(), m, kk, 2);
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < kk; ++j) {
      const int r = i * kk + j;
      const float* row = &out[static_cast<std::size_t>(r) * width];
      CHECK(row[0] == per_pair[2 * r]);
      CHECK(row[1] == per_pair[2 * r + 1]);
      for (int c = 0; c < 4; ++c) CHECK(row[2 + c] == per_query[4 * i + c]);
      CHECK(row[6] == 0.f);
      CHECK(row[7] == 0.f);
      for (int c = 0; c < 3; ++c) CHECK(row[8 + c] == per_neighbour[5 * idx[r] + 1 + c]);
    }
  }
}

TEST_CASE("concat_pair_input rejects overlapping or out-of-range parts") {
  std::vector<float> data(100, 0.f), out(100);
  const k::InputPart overlap[] = {{k::PartSource::kPerQuery, data.data(), 3, 0, 0},
                                  {k::PartSource::kPerQuery, data.data(), 3, 2, 0}};
  CHECK_THROWS_AS(k::concat_pair_input(out.data(), 6, overlap, 2, nullptr, 1, 1, 1), std::invalid_argument);
  const k::InputPart outside[] = {{k::PartSource::kPerQuery, data.data(), 3, 4, 0}};
  CHECK_THROWS_AS(k::concat_pair_input(out.data(), 6, outside, 1, nullptr, 1, 1, 1), std::invalid_argument);
  const k::InputPart no_idx[] = {{k::PartSource::kPerNeighbour, data.data(), 3, 0, 0}};
  CHECK_THROWS_AS(k::concat_pair_input(out.data(), 6, no_idx, 1, nullptr, 1, 1, 1), std::invalid_argument);
}
