// FPS against its plain reference, bit for bit, plus the rule's edge cases.
#include <catch2/catch.hpp>

#include <atomic>
#include <thread>
#include <vector>

#include "kernels/fps.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

std::vector<k::Index> run_fps(const std::vector<float>& xyz, int m, int threads) {
  const int n = static_cast<int>(xyz.size() / 3);
  std::vector<float> ws(k::fps_workspace_floats(n));
  std::vector<k::Index> out(static_cast<std::size_t>(m), -1);
  k::fps(out.data(), xyz.data(), n, m, ws.data(), threads);
  return out;
}

std::vector<k::Index> run_reference(const std::vector<float>& xyz, int m) {
  std::vector<k::Index> out(static_cast<std::size_t>(m), -1);
  k::fps_reference(out.data(), xyz.data(), static_cast<int>(xyz.size() / 3), m);
  return out;
}

}  // namespace

TEST_CASE("fps matches the reference on random sets of several sizes") {
  const auto [n, m] = GENERATE(table<int, int>(
      {{1, 1}, {2, 2}, {17, 5}, {100, 100}, {1000, 250}, {4099, 1024}, {8192, 2048}}));
  const auto xyz = k::test::random_points(n, 100u + static_cast<unsigned>(n));
  const auto ref = run_reference(xyz, m);
  CHECK(ref[0] == 0);
  CHECK(run_fps(xyz, m, 1) == ref);
  CHECK(run_fps(xyz, m, 2) == ref);
}

TEST_CASE("fps picks distinct points while distinct points remain") {
  const auto xyz = k::test::random_points(500, 7u);
  auto picks = run_fps(xyz, 500, 1);
  std::sort(picks.begin(), picks.end());
  CHECK(std::adjacent_find(picks.begin(), picks.end()) == picks.end());
}

TEST_CASE("fps on many exact duplicates follows the rule literally") {
  // 64 distinct locations among 3000 points: after 64 picks every min_d2 is 0 and the rule
  // (largest min_d2, lowest index) picks index 0 again and again.
  const auto xyz = k::test::points_with_duplicates(3000, 64, 11u);
  const auto ref = run_reference(xyz, 200);
  CHECK(run_fps(xyz, 200, 1) == ref);
  CHECK(run_fps(xyz, 200, 2) == ref);
  for (int s = 64; s < 200; ++s) CHECK(ref[s] == 0);
}

TEST_CASE("fps with every point identical returns index 0 throughout") {
  std::vector<float> xyz(3 * 50, 1.5f);
  const auto out = run_fps(xyz, 10, 2);
  CHECK(out == std::vector<k::Index>(10, 0));
}

TEST_CASE("fps breaks ties towards the lower index") {
  // From (0,0,0), points 1 and 2 are equally far: 1 wins; then 2 is the farthest from {0, 1}.
  const std::vector<float> xyz = {0, 0, 0, 1, 0, 0, -1, 0, 0, 0.5f, 0, 0};
  CHECK(run_fps(xyz, 3, 1) == std::vector<k::Index>{0, 1, 2});
  CHECK(run_reference(xyz, 3) == std::vector<k::Index>{0, 1, 2});
}

TEST_CASE("fps with m > n keeps applying the rule") {
  const auto xyz = k::test::random_points(5, 3u);
  const auto ref = run_reference(xyz, 9);
  CHECK(run_fps(xyz, 9, 1) == ref);
  CHECK(ref[5] == 0);  // all min_d2 are 0 after five picks
}

TEST_CASE("fps on a large set with duplicates is identical for 1, 2 and 3 threads") {
  const auto xyz = k::test::points_with_duplicates(70000, 40000, 5u);
  const auto ref = run_reference(xyz, 48);
  CHECK(run_fps(xyz, 48, 1) == ref);
  CHECK(run_fps(xyz, 48, 2) == ref);
  CHECK(run_fps(xyz, 48, 3) == ref);
}

TEST_CASE("fps rejects an empty set") {
  std::vector<float> ws(4);
  k::Index out = 0;
  CHECK_THROWS_AS(k::fps(&out, nullptr, 0, 1, ws.data(), 1), std::invalid_argument);
}

TEST_CASE("fps on degenerate and unbalanced layouts (block grid edge cases)") {
  std::vector<float> line, plane, clustered;
  for (int i = 0; i < 3000; ++i) {
    line.insert(line.end(), {0.f, 0.01f * static_cast<float>(i % 701), 0.f});  // two axes flat
    plane.insert(plane.end(), {static_cast<float>(i % 50), 2.f, static_cast<float>(i / 50)});
  }
  // A dense cluster (most blocks empty) plus a few far outliers, like a LiDAR scan's near field.
  clustered = k::test::random_points(4000, 12u, 0.5f);
  const auto far = k::test::random_points(40, 13u, 30.f);
  clustered.insert(clustered.end(), far.begin(), far.end());
  for (const auto* xyz : {&line, &plane, &clustered}) {
    const auto ref = run_reference(*xyz, 700);
    CHECK(run_fps(*xyz, 700, 1) == ref);
    CHECK(run_fps(*xyz, 700, 2) == ref);
  }
  const auto big = k::test::random_points(20000, 14u);  // an 18 x 18 grid
  CHECK(run_fps(big, 3000, 1) == run_reference(big, 3000));
}

TEST_CASE("fps rejects sets of 2^24 points or more") {
  std::vector<float> ws(4);
  k::Index out = 0;
  const float p[3] = {0.f, 0.f, 0.f};
  CHECK_THROWS_AS(k::fps(&out, p, 1 << 24, 1, ws.data(), 1), std::invalid_argument);
}

// The picked points and the published count: out_xyz holds the picked rows, and a reader on
// another thread that reads rows [0, p) after loading p (acquire) sees their final values while
// the picking goes on (the network's level 0 groups start this way behind the FPS).
TEST_CASE("fps writes the picked points and publishes its picks as it goes") {
  const int n = 8192, m = 2048;
  const auto xyz = k::test::random_points(n, 41u);
  const auto ref = run_reference(xyz, m);
  std::vector<float> ws(k::fps_workspace_floats(n)), picked_xyz(3u * m, -1.f);
  std::vector<k::Index> out(static_cast<std::size_t>(m), -1);
  std::atomic<int> picked{-1};
  std::vector<float> read_xyz(3u * m, -2.f);
  std::vector<k::Index> read_idx(static_cast<std::size_t>(m), -2);
  picked.store(0);
  std::thread reader([&] {
    int done = 0;
    while (done < m) {
      const int p = picked.load(std::memory_order_acquire);
      for (; done < p; ++done) {
        read_idx[static_cast<std::size_t>(done)] = out[static_cast<std::size_t>(done)];
        for (int a = 0; a < 3; ++a)
          read_xyz[3u * static_cast<unsigned>(done) + static_cast<unsigned>(a)] =
              picked_xyz[3u * static_cast<unsigned>(done) + static_cast<unsigned>(a)];
      }
    }
  });
  k::fps(out.data(), xyz.data(), n, m, ws.data(), 1, picked_xyz.data(), &picked);
  reader.join();
  CHECK(picked.load() == m);
  CHECK(out == ref);
  CHECK(read_idx == ref);
  for (int s = 0; s < m; ++s) {
    for (int a = 0; a < 3; ++a) {
      const float expected = xyz[3u * static_cast<unsigned>(ref[static_cast<std::size_t>(s)]) +
                                 static_cast<unsigned>(a)];
      CHECK(picked_xyz[3u * static_cast<unsigned>(s) + static_cast<unsigned>(a)] == expected);
      CHECK(read_xyz[3u * static_cast<unsigned>(s) + static_cast<unsigned>(a)] == expected);
    }
  }
  // m = 0 publishes 0 and writes nothing.
  std::atomic<int> none{-1};
  k::fps(out.data(), xyz.data(), n, 0, ws.data(), 1, picked_xyz.data(), &none);
  CHECK(none.load() == 0);
}
