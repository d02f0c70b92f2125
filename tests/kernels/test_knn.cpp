// The selecting kernels against their plain references, exactly (indices, ties included):
// GridKnn vs knn_reference, BallQuery vs ball_query_reference, at 1 and 2 threads.
// Compiled with -ffp-contract=off (CMakeLists.txt): the hand-written expectations below compute
// d2 = (dx*dx + dy*dy) + dz*dz with the kernels' rounding.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "kernels/ball_query.hpp"
#include "kernels/knn.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

int count_of(const std::vector<float>& xyz) { return static_cast<int>(xyz.size() / 3); }

std::vector<k::Index> knn_ref(const std::vector<float>& q, const std::vector<float>& xyz, int kk,
                              std::vector<float>* d2 = nullptr) {
  std::vector<k::Index> idx(q.size() / 3 * static_cast<std::size_t>(kk), -1);
  if (d2 != nullptr) d2->assign(idx.size(), -1.f);
  k::knn_reference(idx.data(), d2 != nullptr ? d2->data() : nullptr, q.data(), count_of(q),
                   xyz.data(), count_of(xyz), kk);
  return idx;
}

std::vector<k::Index> grid_search(const k::GridKnn& grid, const std::vector<float>& q, int kk,
                                  int threads) {
  std::vector<k::Index> idx(q.size() / 3 * static_cast<std::size_t>(kk), -1);
  grid.search(idx.data(), q.data(), count_of(q), kk, threads);
  return idx;
}

// GridKnn over xyz must reproduce knn_reference exactly, at 1 and 2 threads (bit-identical).
void check_grid(const std::vector<float>& q, const std::vector<float>& xyz, int kk) {
  k::GridKnn grid;
  grid.reserve(count_of(xyz));
  grid.set_points(xyz.data(), count_of(xyz));
  REQUIRE(grid.size() == count_of(xyz));
  const auto ref = knn_ref(q, xyz, kk);
  const auto one = grid_search(grid, q, kk, 1);
  const auto two = grid_search(grid, q, kk, 2);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < ref.size(); ++i) differ += one[i] != ref[i];
  INFO("n " << count_of(xyz) << ", m " << count_of(q) << ", k " << kk << ": " << differ
            << " indices differ");
  CHECK(differ == 0);
  CHECK(two == one);
}

}  // namespace

TEST_CASE("knn_reference orders by d2 then index and pads k > n with the nearest") {
  // Points 1 and 3 tie at d2 = 1, point 0 is farther, point 2 nearest.
  const std::vector<float> xyz = {2, 0, 0, 1, 0, 0, 0.5f, 0, 0, 0, 1, 0};
  const std::vector<float> q = {0, 0, 0};
  std::vector<float> d2;
  CHECK(knn_ref(q, xyz, 6, &d2) == std::vector<k::Index>{2, 1, 3, 0, 2, 2});
  CHECK(d2 == std::vector<float>{0.25f, 1.f, 1.f, 4.f, 0.25f, 0.25f});
}

TEST_CASE("GridKnn matches knn_reference on random data") {
  const auto [m, n, kk] = GENERATE(table<int, int, int>({{1, 1, 1},
                                                         {10, 7, 3},
                                                         {100, 300, 8},
                                                         {2048, 1024, 8},
                                                         {500, 8192, 32},
                                                         {64, 5000, k::GridKnn::kMaxK}}));
  const auto xyz = k::test::random_points(n, 1000u + static_cast<unsigned>(n));
  const auto q = k::test::random_points(m, 2000u + static_cast<unsigned>(m));
  check_grid(q, xyz, kk);
}

TEST_CASE("GridKnn matches knn_reference at the engine's shapes (scan-like sets)") {
  // Pyramid level 0 grouping (2048 FPS centroids into the 8192 points, k = 32), the cost
  // volume's query (k = 6) and self (k = 4) searches, the set upconv's (k = 8).
  const auto scan = k::test::scan_points(8192, 3u);
  const std::vector<float> centroids(scan.begin(), scan.begin() + 3 * 2048);
  check_grid(centroids, scan, 32);
  const auto level0 = k::test::scan_points(2048, 4u), level1 = k::test::scan_points(1024, 5u);
  check_grid(k::test::scan_points(2048, 6u), level0, 6);
  check_grid(level0, level0, 4);
  check_grid(level0, level1, 8);
}

TEST_CASE("GridKnn of a set into itself returns each point first") {
  const auto xyz = k::test::random_points(1500, 4u);
  k::GridKnn grid;
  grid.set_points(xyz.data(), 1500);
  const auto r = grid_search(grid, xyz, 6, 2);
  for (int i = 0; i < 1500; ++i) CHECK(r[static_cast<std::size_t>(i) * 6] == i);
  check_grid(xyz, xyz, 6);
}

TEST_CASE("GridKnn with many exact duplicates orders ties by index") {
  const auto xyz = k::test::points_with_duplicates(4000, 300, 21u);
  const auto q = k::test::points_with_duplicates(700, 300, 21u);  // the same 300 locations
  check_grid(q, xyz, 16);
  check_grid(xyz, xyz, 32);
  // Every point repeated 3 times on a lattice (the cyclic sampling of a small frame).
  std::vector<float> lattice;
  for (int x = 0; x < 12; ++x)
    for (int z = 0; z < 12; ++z)
      for (int rep = 0; rep < 3; ++rep) lattice.insert(lattice.end(), {0.5f * x, 0.f, 0.5f * z});
  const std::vector<float> lq = {1.25f, 0.f, 1.25f, 0.f, 0.f, 0.f, 2.5f, 0.f, 2.5f, -1.f, 0.f, 7.f};
  for (const int kk : {1, 3, 5, 16, 40}) check_grid(lq, lattice, kk);
  // 3000 equal points in one cell, more than any k: every tie at the k-th distance must go to
  // the lowest indices.
  std::vector<float> pile;
  for (int i = 0; i < 3000; ++i) pile.insert(pile.end(), {1.f, 2.f, 3.f});
  const auto around = k::test::random_points(500, 22u, 5.f);
  pile.insert(pile.end(), around.begin(), around.end());
  const auto pq = k::test::random_points(50, 23u, 6.f);
  for (const int kk : {1, 7, 200, k::GridKnn::kMaxK}) check_grid(pq, pile, kk);
}

TEST_CASE("GridKnn at every k up to 33 (the vectorised list's widths), with ties") {
  // The sorted list moves in vectors of 4 keys up to k = 32 (a partial last vector when k is
  // not a multiple of 4) and element by element above: every width, on duplicated points.
  const auto xyz = k::test::points_with_duplicates(1500, 200, 31u);
  const auto q = k::test::points_with_duplicates(150, 200, 31u);
  for (int kk = 1; kk <= 33; ++kk) check_grid(q, xyz, kk);
}

TEST_CASE("GridKnn on an integer grid (points on cell boundaries, many equal distances)") {
  const auto xyz = k::test::grid_points(12, 9u);  // 1728 points
  check_grid(xyz, xyz, 27);
  std::vector<float> half = xyz;  // queries half way between grid points: more ties
  for (auto& v : half) v += 0.5f;
  check_grid(half, xyz, 8);
}

TEST_CASE("GridKnn with k > n pads with the nearest, k == n returns every point") {
  const auto xyz = k::test::random_points(5, 8u);
  const auto q = k::test::random_points(9, 10u);
  check_grid(q, xyz, 5);
  check_grid(q, xyz, 12);
  k::GridKnn grid;
  grid.set_points(xyz.data(), 5);
  const auto r = grid_search(grid, q, 12, 1);
  for (std::size_t i = 0; i < 9; ++i) {
    std::vector<k::Index> first(r.begin() + static_cast<std::ptrdiff_t>(12 * i),
                                r.begin() + static_cast<std::ptrdiff_t>(12 * i + 5));
    std::sort(first.begin(), first.end());
    CHECK(first == std::vector<k::Index>{0, 1, 2, 3, 4});  // all n points, once each
    for (std::size_t j = 5; j < 12; ++j) CHECK(r[12 * i + j] == r[12 * i]);
  }
}

TEST_CASE("GridKnn on a single point, identical points and degenerate extents") {
  const std::vector<float> one = {1.f, 2.f, 3.f};
  check_grid(k::test::random_points(20, 3u), one, 1);
  check_grid(k::test::random_points(20, 3u), one, 4);  // k > n = 1
  const std::vector<float> same(3 * 40, 0.25f);        // zero extent on every axis
  check_grid(k::test::random_points(20, 5u), same, 10);
  check_grid(same, same, 40);
  std::vector<float> line, plane, vertical;
  for (int i = 0; i < 600; ++i) {
    line.insert(line.end(), {0.25f * static_cast<float>(i % 97), 0.f, 0.f});
    plane.insert(plane.end(), {static_cast<float>(i % 25), 1.f, static_cast<float>(i / 25)});
    vertical.insert(vertical.end(), {0.f, 0.01f * static_cast<float>(i), 0.f});
  }
  check_grid(line, line, 9);
  check_grid(k::test::random_points(200, 92u), plane, 20);
  check_grid({0.f, 1.f, 0.f, 3.f, 2.f, 1.f}, vertical, 8);
}

TEST_CASE("GridKnn with queries outside the grid") {
  const auto xyz = k::test::scan_points(3000, 30u);
  std::vector<float> q;
  // Beyond every face, edge and corner of the bounding box, near and far.
  for (const float d : {0.5f, 3.f, 40.f, 1000.f})
    for (int sx = -1; sx <= 1; ++sx)
      for (int sy = -1; sy <= 1; ++sy)
        for (int sz = -1; sz <= 1; ++sz) {
          if (sx == 0 && sy == 0 && sz == 0) continue;
          q.insert(q.end(), {static_cast<float>(sx) * (30.f + d),
                             -0.45f + static_cast<float>(sy) * (1.55f + d),
                             static_cast<float>(sz) * (30.f + d)});
        }
  auto wide = k::test::random_points(500, 31u, 80.f);  // a box larger than the set's
  q.insert(q.end(), wide.begin(), wide.end());
  for (const int kk : {1, 6, 32}) check_grid(q, xyz, kk);
}

TEST_CASE("GridKnn with a dense cluster and sparse outliers (uneven occupancy)") {
  auto xyz = k::test::random_points(4000, 40u, 0.5f);      // a 1 m cube of 4000 points
  const auto far = k::test::random_points(40, 41u, 50.f);  // and a few spread over 100 m
  xyz.insert(xyz.end(), far.begin(), far.end());
  auto q = k::test::random_points(300, 42u, 0.6f);
  const auto q_far = k::test::random_points(300, 43u, 60.f);
  q.insert(q.end(), q_far.begin(), q_far.end());
  check_grid(q, xyz, 8);
  check_grid(q, xyz, 64);
}

TEST_CASE("GridKnn on equal coordinates along one axis") {
  std::vector<float> xyz = k::test::random_points(3000, 90u);
  for (std::size_t i = 0; i < xyz.size(); i += 3)
    xyz[i] = std::round(xyz[i] / 5.f);  // 5 distinct x
  const auto q = k::test::random_points(400, 91u);
  check_grid(q, xyz, 12);
  check_grid(xyz, xyz, 5);
}

TEST_CASE("GridKnn can be rebound to smaller and larger sets and reused") {
  k::GridKnn grid;
  grid.reserve(3000);
  for (const int n : {1000, 2900, 300, 4500, 1}) {
    const auto xyz = k::test::scan_points(n, 50u + static_cast<unsigned>(n));
    const auto q = k::test::scan_points(300, 60u + static_cast<unsigned>(n));
    grid.set_points(xyz.data(), n);
    INFO("n " << n);
    CHECK(grid.size() == n);
    CHECK(std::vector<float>(grid.xyz(), grid.xyz() + 3 * n) == xyz);  // the points as given
    CHECK(grid_search(grid, q, 8, 2) == knn_ref(q, xyz, 8));
  }
}

TEST_CASE("GridKnn search is const and independent per query") {
  // A query's row does not depend on the other queries of the call: searching a subset gives
  // the same rows.
  const auto xyz = k::test::scan_points(5000, 70u);
  const auto q = k::test::scan_points(1000, 71u);
  k::GridKnn grid;
  grid.set_points(xyz.data(), 5000);
  const auto all = grid_search(grid, q, 16, 2);
  const std::vector<float> tail(q.begin() + 3 * 700, q.end());
  const auto part = grid_search(grid, tail, 16, 2);
  CHECK(part == std::vector<k::Index>(all.begin() + 700 * 16, all.end()));
}

TEST_CASE("knn_reference rejects bad sizes") {
  const std::vector<float> xyz = {0, 0, 0}, q = {1, 1, 1};
  std::vector<k::Index> idx(4);
  CHECK_THROWS_AS(k::knn_reference(idx.data(), nullptr, q.data(), 1, xyz.data(), 0, 1),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::knn_reference(idx.data(), nullptr, q.data(), 1, xyz.data(), 1, 0),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::knn_reference(idx.data(), nullptr, q.data(), -1, xyz.data(), 1, 1),
                  std::invalid_argument);
  CHECK_NOTHROW(k::knn_reference(idx.data(), nullptr, q.data(), 0, xyz.data(), 1, 1));
}

// ---------------------------------------------------------------------------------------------
// Ball query.

namespace {

std::vector<k::Index> ball(const std::vector<float>& q, const std::vector<float>& xyz, float r,
                           int kk, int threads) {
  k::BallQuery bq;
  bq.reserve(count_of(xyz));
  bq.set_points(xyz.data(), count_of(xyz));
  std::vector<k::Index> out(q.size() / 3 * static_cast<std::size_t>(kk), -1);
  bq.search(out.data(), q.data(), count_of(q), r, kk, threads);
  return out;
}

std::vector<k::Index> ball_ref(const std::vector<float>& q, const std::vector<float>& xyz, float r,
                               int kk) {
  std::vector<k::Index> out(q.size() / 3 * static_cast<std::size_t>(kk), -1);
  k::ball_query_reference(out.data(), q.data(), count_of(q), xyz.data(), count_of(xyz), r, kk);
  return out;
}

void check_ball(const std::vector<float>& q, const std::vector<float>& xyz, float r, int kk) {
  const auto ref = ball_ref(q, xyz, r, kk);
  const auto one = ball(q, xyz, r, kk, 1);
  INFO("n " << count_of(xyz) << ", m " << count_of(q) << ", r " << r << ", k " << kk);
  CHECK(one == ref);
  CHECK(ball(q, xyz, r, kk, 2) == one);
}

}  // namespace

TEST_CASE("BallQuery matches ball_query_reference") {
  // n around the 16-lane blocks of the vectorised scan: 1, 15, 16, 17, 33, ...
  const auto [n, r, kk] = GENERATE(table<int, float, int>({{1, 1.f, 4},
                                                           {15, 8.f, 4},
                                                           {16, 8.f, 16},
                                                           {17, 8.f, 20},
                                                           {33, 5.f, 8},
                                                           {500, 2.f, 8},
                                                           {3000, 1.5f, 32},
                                                           {3000, 6.f, 16},
                                                           {3001, 30.f, 64}}));
  const auto xyz = k::test::random_points(n, 70u + static_cast<unsigned>(n));
  const auto q = k::test::random_points(300, 80u);
  check_ball(q, xyz, r, kk);
}

TEST_CASE("BallQuery at the engine's shapes") {
  const auto scan = k::test::scan_points(8192, 81u);
  const std::vector<float> centroids(scan.begin(), scan.begin() + 3 * 2048);
  check_ball(centroids, scan, 1.f, 32);
  const auto level0 = k::test::scan_points(2048, 82u);
  check_ball(k::test::scan_points(1024, 83u), level0, 2.f, 32);
}

TEST_CASE(
    "BallQuery takes the first members in index order and pads a short group with the first") {
  // Members of the ball around the origin: indices 1 and 3 (index 2 is outside).
  const std::vector<float> xyz = {5, 0, 0, 0.5f, 0, 0, 3, 0, 0, -1, 0, 0};
  const std::vector<float> q = {0, 0, 0};
  CHECK(ball(q, xyz, 1.f, 4, 1) == std::vector<k::Index>{1, 3, 1, 1});
  CHECK(ball(q, xyz, 10.f, 2, 1) ==
        std::vector<k::Index>{0, 1});  // first in index order, not nearest
  CHECK(ball_ref(q, xyz, 1.f, 4) == std::vector<k::Index>{1, 3, 1, 1});
  CHECK(ball_ref(q, xyz, 10.f, 2) == std::vector<k::Index>{0, 1});
}

TEST_CASE("BallQuery includes points at exactly the radius (d2 <= r*r)") {
  // d2 = 1 exactly for points 0 and 2, r = 1: both members; point 1 at d2 = 1.0000001 is not.
  const float just_out = std::nextafter(1.f, 2.f);
  const std::vector<float> xyz = {1, 0, 0, 0, just_out, 0, 0, 0, -1};
  const std::vector<float> q = {0, 0, 0};
  CHECK(ball(q, xyz, 1.f, 3, 1) == std::vector<k::Index>{0, 2, 0});
  CHECK(ball_ref(q, xyz, 1.f, 3) == std::vector<k::Index>{0, 2, 0});
}

TEST_CASE("BallQuery with no member fills the group with the nearest point") {
  const std::vector<float> xyz = {5, 0, 0, 4, 0, 0, -4, 0, 0};
  const std::vector<float> q = {0, 0, 0, 10, 0, 0};
  // Query 0: points 1 and 2 tie at d2 = 16, the lower index wins. Query 1: point 0.
  CHECK(ball(q, xyz, 1.f, 3, 2) == std::vector<k::Index>{1, 1, 1, 0, 0, 0});
  CHECK(ball_ref(q, xyz, 1.f, 3) == std::vector<k::Index>{1, 1, 1, 0, 0, 0});
  // Empty balls where the nearest point sits in the last, partial 16-lane block.
  std::vector<float> many = k::test::random_points(37, 84u, 1.f);
  for (auto& v : many) v += 100.f;
  many[3 * 36] = many[3 * 36 + 1] = many[3 * 36 + 2] = 50.f;  // point 36, nearest to the origin
  CHECK(ball(q, many, 1.f, 2, 1) == std::vector<k::Index>{36, 36, 36, 36});
  check_ball(k::test::random_points(200, 85u, 40.f), many, 0.5f, 4);
}

TEST_CASE("BallQuery with radius 0 groups exact duplicates only") {
  const auto xyz = k::test::points_with_duplicates(800, 100, 31u);
  check_ball(xyz, xyz, 0.f, 8);
  const auto ref = ball_ref(xyz, xyz, 0.f, 8);
  for (std::size_t i = 0; i < 800; ++i)  // every member is a copy of the query
    for (std::size_t j = 0; j < 8; ++j)
      for (std::size_t c = 0; c < 3; ++c)
        CHECK(xyz[3 * static_cast<std::size_t>(ref[8 * i + j]) + c] == xyz[3 * i + c]);
}

TEST_CASE("BallQuery can be rebound to smaller and larger sets") {
  k::BallQuery bq;
  bq.reserve(1000);
  for (const int n : {1000, 37, 1500, 16, 1}) {
    const auto xyz = k::test::random_points(n, 90u + static_cast<unsigned>(n));
    const auto q = k::test::random_points(100, 91u);
    bq.set_points(xyz.data(), n);
    CHECK(bq.size() == n);
    std::vector<k::Index> out(100 * 8);
    bq.search(out.data(), q.data(), 100, 4.f, 8, 2);
    INFO("n " << n);
    CHECK(out == ball_ref(q, xyz, 4.f, 8));
  }
}

TEST_CASE("BallQuery and its reference reject bad arguments") {
  const std::vector<float> xyz = {0, 0, 0, 1, 0, 0}, q = {0, 0, 0};
  std::vector<k::Index> out(8);
  k::BallQuery unbound;
  CHECK_THROWS_AS(unbound.search(out.data(), q.data(), 1, 1.f, 2, 1),
                  std::invalid_argument);  // no set yet
  CHECK_THROWS_AS(unbound.set_points(xyz.data(), 0), std::invalid_argument);
  k::BallQuery bq;
  bq.set_points(xyz.data(), 2);
  CHECK_THROWS_AS(bq.search(out.data(), q.data(), 1, 1.f, 0, 1), std::invalid_argument);
  CHECK_THROWS_AS(bq.search(out.data(), q.data(), -1, 1.f, 2, 1), std::invalid_argument);
  CHECK_THROWS_AS(bq.search(out.data(), q.data(), 1, -0.5f, 2, 1), std::invalid_argument);
  CHECK_THROWS_AS(bq.search(out.data(), q.data(), 1, std::numeric_limits<float>::quiet_NaN(), 2, 1),
                  std::invalid_argument);
  CHECK_NOTHROW(bq.search(out.data(), q.data(), 0, 1.f, 2, 2));
  CHECK_THROWS_AS(k::ball_query_reference(out.data(), q.data(), 1, xyz.data(), 0, 1.f, 2),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::ball_query_reference(out.data(), q.data(), 1, xyz.data(), 2, 1.f, 0),
                  std::invalid_argument);
  CHECK_THROWS_AS(k::ball_query_reference(out.data(), q.data(), -1, xyz.data(), 2, 1.f, 1),
                  std::invalid_argument);
}
