// kNN backends and ball query against their plain references, by indices and exact distances.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "kernels/knn.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

struct Result {
  std::vector<k::Index> idx;
  std::vector<float> d2;
  bool operator==(const Result& o) const { return idx == o.idx && d2 == o.d2; }
};

Result reference(const std::vector<float>& q, const std::vector<float>& xyz, int kk) {
  const int m = static_cast<int>(q.size() / 3), n = static_cast<int>(xyz.size() / 3);
  Result r{std::vector<k::Index>(static_cast<std::size_t>(m) * kk), std::vector<float>(static_cast<std::size_t>(m) * kk)};
  k::knn_reference(r.idx.data(), r.d2.data(), q.data(), m, xyz.data(), n, kk);
  return r;
}

Result search(const k::KnnIndex& index, const std::vector<float>& q, int kk, int threads,
              k::KnnBackend backend) {
  const int m = static_cast<int>(q.size() / 3);
  Result r{std::vector<k::Index>(static_cast<std::size_t>(m) * kk, -1), std::vector<float>(static_cast<std::size_t>(m) * kk, -1.f)};
  index.search(r.idx.data(), r.d2.data(), q.data(), m, kk, threads, backend);
  return r;
}

// Every backend and thread count must reproduce the reference exactly.
void check_all_backends(const std::vector<float>& q, const std::vector<float>& xyz, int kk) {
  k::KnnIndex index;
  index.set_points(xyz.data(), static_cast<int>(xyz.size() / 3), true);
  index.build_flann_tree();
  const Result ref = reference(q, xyz, kk);
  for (const auto backend : {k::KnnBackend::kBruteForce, k::KnnBackend::kKdTree, k::KnnBackend::kFlann,
                             k::KnnBackend::kAuto}) {
    for (const int threads : {1, 2}) {
      INFO("backend " << static_cast<int>(backend) << ", threads " << threads);
      CHECK(search(index, q, kk, threads, backend) == ref);
    }
  }
}

}  // namespace

TEST_CASE("knn matches the reference on random data") {
  const auto [m, n, kk] = GENERATE(table<int, int, int>({{1, 1, 1}, {10, 7, 3}, {100, 300, 8},
                                                         {2048, 1024, 8}, {500, 8192, 32},
                                                         {64, 5000, 256}}));
  const auto xyz = k::test::random_points(n, 1000u + static_cast<unsigned>(n));
  const auto q = k::test::random_points(m, 2000u + static_cast<unsigned>(m));
  check_all_backends(q, xyz, kk);
}

TEST_CASE("knn of a set into itself returns each point first") {
  const auto xyz = k::test::random_points(1500, 4u);
  k::KnnIndex index;
  index.set_points(xyz.data(), 1500, true);
  index.build_flann_tree();
  for (const auto backend : {k::KnnBackend::kBruteForce, k::KnnBackend::kKdTree, k::KnnBackend::kFlann}) {
    const Result r = search(index, xyz, 6, 2, backend);
    for (int i = 0; i < 1500; ++i) {
      CHECK(r.idx[static_cast<std::size_t>(i) * 6] == i);
      CHECK(r.d2[static_cast<std::size_t>(i) * 6] == 0.f);
    }
  }
  check_all_backends(xyz, xyz, 6);
}

TEST_CASE("knn with many exact duplicates orders ties by index on every backend") {
  const auto xyz = k::test::points_with_duplicates(4000, 300, 21u);
  const auto q = k::test::points_with_duplicates(700, 300, 21u);  // the same 300 locations
  check_all_backends(q, xyz, 16);
  check_all_backends(xyz, xyz, 32);
}

TEST_CASE("knn on an integer grid (many equal distances) is exact on every backend") {
  const auto xyz = k::test::grid_points(12, 9u);  // 1728 points
  check_all_backends(xyz, xyz, 27);
  std::vector<float> half = xyz;  // queries half way between grid points: more ties
  for (auto& v : half) v += 0.5f;
  check_all_backends(half, xyz, 8);
}

TEST_CASE("knn with k > n pads with the first neighbour, k == n returns all points") {
  const auto xyz = k::test::random_points(5, 8u);
  const auto q = k::test::random_points(9, 10u);
  check_all_backends(q, xyz, 5);
  check_all_backends(q, xyz, 12);
  k::KnnIndex index;
  index.set_points(xyz.data(), 5, false);
  const Result r = search(index, q, 12, 1, k::KnnBackend::kBruteForce);
  for (int i = 0; i < 9; ++i) {
    for (int j = 5; j < 12; ++j) {
      CHECK(r.idx[static_cast<std::size_t>(i) * 12 + j] == r.idx[static_cast<std::size_t>(i) * 12]);
      CHECK(r.d2[static_cast<std::size_t>(i) * 12 + j] == r.d2[static_cast<std::size_t>(i) * 12]);
    }
  }
}

TEST_CASE("knn on a single point and on identical points") {
  const std::vector<float> one = {1.f, 2.f, 3.f};
  check_all_backends(k::test::random_points(20, 3u), one, 4);
  const std::vector<float> same(3 * 40, 0.25f);
  check_all_backends(k::test::random_points(20, 5u), same, 10);
  check_all_backends(same, same, 40);
}

TEST_CASE("knn without a tree: auto falls back to brute force, explicit KD tree throws") {
  const auto xyz = k::test::random_points(9000, 12u);
  const auto q = k::test::random_points(50, 13u);
  k::KnnIndex index;
  index.set_points(xyz.data(), 9000, false);
  CHECK_FALSE(index.has_kd_tree());
  CHECK(search(index, q, 4, 1, k::KnnBackend::kAuto) == reference(q, xyz, 4));
  std::vector<k::Index> idx(50 * 4);
  CHECK_THROWS_AS(index.search(idx.data(), nullptr, q.data(), 50, 4, 1, k::KnnBackend::kKdTree),
                  std::logic_error);
  CHECK_FALSE(index.has_flann_tree());
  CHECK_THROWS_AS(index.search(idx.data(), nullptr, q.data(), 50, 4, 1, k::KnnBackend::kFlann),
                  std::logic_error);
  CHECK_THROWS_AS(index.search(idx.data(), nullptr, q.data(), 50, 0, 1), std::invalid_argument);
}

TEST_CASE("knn index can be rebound to another set and reused") {
  k::KnnIndex index;
  index.reserve(3000);
  for (unsigned s = 0; s < 3; ++s) {
    const auto xyz = k::test::random_points(1000 + 900 * static_cast<int>(s), 50u + s);
    const auto q = k::test::random_points(64, 60u + s);
    index.set_points(xyz.data(), static_cast<int>(xyz.size() / 3), true);
    CHECK_FALSE(index.has_flann_tree());  // dropped with the previous set
    index.build_flann_tree();
    CHECK(search(index, q, 8, 2, k::KnnBackend::kKdTree) == reference(q, xyz, 8));
    CHECK(search(index, q, 8, 2, k::KnnBackend::kFlann) == reference(q, xyz, 8));
    CHECK(search(index, q, 8, 2, k::KnnBackend::kBruteForce) == reference(q, xyz, 8));
  }
}

namespace {

std::vector<k::Index> ball(const std::vector<float>& q, const std::vector<float>& xyz, float r,
                           int kk, int threads) {
  k::KnnIndex index;
  index.set_points(xyz.data(), static_cast<int>(xyz.size() / 3), false);
  std::vector<k::Index> out(q.size() / 3 * kk, -1);
  index.ball_query(out.data(), q.data(), static_cast<int>(q.size() / 3), r, kk, threads);
  return out;
}

std::vector<k::Index> ball_reference(const std::vector<float>& q, const std::vector<float>& xyz,
                                     float r, int kk) {
  std::vector<k::Index> out(q.size() / 3 * kk, -1);
  k::ball_query_reference(out.data(), q.data(), static_cast<int>(q.size() / 3), xyz.data(),
                          static_cast<int>(xyz.size() / 3), r, kk);
  return out;
}

}  // namespace

TEST_CASE("ball query matches the reference") {
  const auto [n, r, kk] = GENERATE(table<int, float, int>({{1, 1.f, 4}, {500, 2.f, 8},
                                                           {3000, 1.5f, 32}, {3000, 6.f, 16}}));
  const auto xyz = k::test::random_points(n, 70u + static_cast<unsigned>(n));
  const auto q = k::test::random_points(300, 80u);
  const auto ref = ball_reference(q, xyz, r, kk);
  CHECK(ball(q, xyz, r, kk, 1) == ref);
  CHECK(ball(q, xyz, r, kk, 2) == ref);
}

TEST_CASE("ball query takes the first members in index order and pads with the first") {
  // Members of the ball around the origin: indices 1 and 3 (index 2 is outside).
  const std::vector<float> xyz = {5, 0, 0, 0.5f, 0, 0, 3, 0, 0, -1, 0, 0};
  const std::vector<float> q = {0, 0, 0};
  CHECK(ball(q, xyz, 1.f, 4, 1) == std::vector<k::Index>{1, 3, 1, 1});
  CHECK(ball(q, xyz, 10.f, 2, 1) == std::vector<k::Index>{0, 1});  // first in index order, not nearest
}

TEST_CASE("ball query with no member fills the group with the nearest point") {
  const std::vector<float> xyz = {5, 0, 0, 4, 0, 0, -4, 0, 0};
  const std::vector<float> q = {0, 0, 0, 10, 0, 0};
  // Query 0: points 1 and 2 tie at d2 = 16, the lower index wins. Query 1: point 0.
  CHECK(ball(q, xyz, 1.f, 3, 2) == std::vector<k::Index>{1, 1, 1, 0, 0, 0});
  CHECK(ball_reference(q, xyz, 1.f, 3) == std::vector<k::Index>{1, 1, 1, 0, 0, 0});
}

TEST_CASE("ball query with radius 0 groups exact duplicates only") {
  const auto xyz = k::test::points_with_duplicates(800, 100, 31u);
  const auto ref = ball_reference(xyz, xyz, 0.f, 8);
  CHECK(ball(xyz, xyz, 0.f, 8, 2) == ref);
}

TEST_CASE("knn on points with equal coordinates along the split axis (KD tree median ties)") {
  // Few distinct x values, so the tree's median splits fall inside runs of equal coordinates.
  std::vector<float> xyz = k::test::random_points(3000, 90u);
  for (std::size_t i = 0; i < xyz.size(); i += 3) xyz[i] = std::round(xyz[i] / 5.f);
  const auto q = k::test::random_points(400, 91u);
  check_all_backends(q, xyz, 12);
  check_all_backends(xyz, xyz, 5);
}

TEST_CASE("knn on degenerate sets: a line and a plane") {
  std::vector<float> line, plane;
  for (int i = 0; i < 600; ++i) {
    line.insert(line.end(), {0.25f * static_cast<float>(i % 97), 0.f, 0.f});
    plane.insert(plane.end(), {static_cast<float>(i % 25), 1.f, static_cast<float>(i / 25)});
  }
  check_all_backends(line, line, 9);
  check_all_backends(k::test::random_points(200, 92u), plane, 20);
}
