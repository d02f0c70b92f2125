// Bit-exact parity of the selecting kernels with the PyTorch reference, on its golden vectors
// (tests/data/README.md): FPS picks, the neighbour tables of every stage, and the warps that feed
// them. Each kNN table is checked with GridKnn (the engine's search) at 1 and 2 threads and with
// knn_reference; a pyramid level whose config grouping is "ball" is checked with BallQuery and
// ball_query_reference instead (the golden configs in tests/data group every level by kNN).
#include <catch2/catch.hpp>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/ball_query.hpp"
#include "kernels/fps.hpp"
#include "kernels/knn.hpp"
#include "kernels/quaternion.hpp"

namespace k = dslo::kernels;

namespace {

// Minimal safetensors reader for the test (F32 and I32 only; the files are ours and small).
class Golden {
 public:
  explicit Golden(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot open " + path);
    std::uint64_t header_len = 0;
    in.read(reinterpret_cast<char*>(&header_len), 8);
    std::string header(header_len, '\0');
    in.read(header.data(), static_cast<std::streamsize>(header_len));
    std::stringstream rest;
    rest << in.rdbuf();
    data_ = rest.str();
    const nlohmann::json table = nlohmann::json::parse(header);
    for (auto it = table.begin(); it != table.end(); ++it) {
      const std::string& name = it.key();
      const nlohmann::json& t = it.value();
      if (name == "__metadata__") {
        for (auto m = t.begin(); m != t.end(); ++m)
          metadata_[m.key()] = m.value().get<std::string>();
        continue;
      }
      Entry e;
      e.dtype = t.at("dtype").get<std::string>();
      e.shape = t.at("shape").get<std::vector<int>>();
      e.begin = t.at("data_offsets").at(0).get<std::size_t>();
      e.end = t.at("data_offsets").at(1).get<std::size_t>();
      entries_[name] = e;
    }
  }
  bool has(const std::string& name) const { return entries_.count(name) != 0; }
  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const auto& kv : entries_) out.push_back(kv.first);
    return out;
  }
  const std::vector<int>& shape(const std::string& name) const { return entries_.at(name).shape; }
  /// A string of the file's __metadata__ (safetensors metadata values are strings).
  const std::string& metadata(const std::string& key) const { return metadata_.at(key); }
  std::vector<float> f32(const std::string& name) const { return read<float>(name, "F32"); }
  std::vector<k::Index> i32(const std::string& name) const { return read<k::Index>(name, "I32"); }

 private:
  struct Entry {
    std::string dtype;
    std::vector<int> shape;
    std::size_t begin = 0, end = 0;
  };
  template <typename T>
  std::vector<T> read(const std::string& name, const char* dtype) const {
    const Entry& e = entries_.at(name);
    if (e.dtype != dtype) throw std::runtime_error(name + " is not " + dtype);
    std::vector<T> out((e.end - e.begin) / sizeof(T));
    std::memcpy(out.data(), data_.data() + e.begin, e.end - e.begin);
    return out;
  }
  std::string data_;
  std::map<std::string, Entry> entries_;
  std::map<std::string, std::string> metadata_;
};

std::string data_path(const char* file) { return std::string(DSLO_TEST_DATA_DIR) + "/" + file; }

std::vector<float> gather_xyz(const std::vector<float>& xyz, const std::vector<k::Index>& idx) {
  std::vector<float> out;
  out.reserve(idx.size() * 3);
  for (const k::Index i : idx)
    out.insert(out.end(), &xyz[3 * static_cast<std::size_t>(i)],
               &xyz[3 * static_cast<std::size_t>(i)] + 3);
  return out;
}

// The pyramid xyz of one frame, levels -1 (the sampled points) to 3, from our own FPS; checks
// every pick against the golden one.
std::vector<std::vector<float>> check_pyramid(const Golden& g, const std::string& frame) {
  std::vector<std::vector<float>> xyz = {g.f32(frame + "preprocessed")};
  for (int l = 0; l < 4; ++l) {
    const std::string name = frame + "pyramid.l" + std::to_string(l) + ".fps_idx";
    const auto expected = g.i32(name);
    const auto& parent = xyz.back();
    const int n = static_cast<int>(parent.size() / 3), m = static_cast<int>(expected.size());
    std::vector<float> ws(k::fps_workspace_floats(n));
    for (const int threads : {1, 2}) {
      std::vector<k::Index> picks(static_cast<std::size_t>(m));
      k::fps(picks.data(), parent.data(), n, m, ws.data(), threads);
      INFO(name << " (" << n << " -> " << m << "), threads " << threads);
      CHECK(picks == expected);
    }
    xyz.push_back(gather_xyz(parent, expected));
    const std::string stored = frame + "pyramid.l" + std::to_string(l) + ".xyz";
    if (g.has(stored)) CHECK(g.f32(stored) == xyz.back());
  }
  return xyz;
}

// kNN of queries into points against a golden (m, k) table: GridKnn at 1 and 2 threads, and
// the plain reference.
void check_knn(const std::string& name, const std::vector<float>& queries,
               const std::vector<float>& points, const std::vector<k::Index>& expected, int kk) {
  const int m = static_cast<int>(queries.size() / 3), n = static_cast<int>(points.size() / 3);
  REQUIRE(expected.size() == static_cast<std::size_t>(m) * kk);
  k::GridKnn grid;
  grid.reserve(n);
  grid.set_points(points.data(), n);
  for (const int threads : {1, 2}) {
    std::vector<k::Index> got(expected.size(), -1);
    grid.search(got.data(), queries.data(), m, kk, threads);
    INFO(name << ": GridKnn, threads " << threads);
    CHECK(got == expected);
  }
  std::vector<k::Index> ref(expected.size(), -1);
  k::knn_reference(ref.data(), nullptr, queries.data(), m, points.data(), n, kk);
  INFO(name << ": knn_reference");
  CHECK(ref == expected);
}

// Ball query grouping against a golden (m, k) table: BallQuery at 1 and 2 threads, the reference.
void check_ball(const std::string& name, const std::vector<float>& queries,
                const std::vector<float>& points, float radius,
                const std::vector<k::Index>& expected, int kk) {
  const int m = static_cast<int>(queries.size() / 3), n = static_cast<int>(points.size() / 3);
  REQUIRE(expected.size() == static_cast<std::size_t>(m) * kk);
  k::BallQuery ball;
  ball.set_points(points.data(), n);
  for (const int threads : {1, 2}) {
    std::vector<k::Index> got(expected.size(), -1);
    ball.search(got.data(), queries.data(), m, radius, kk, threads);
    INFO(name << ": BallQuery, threads " << threads);
    CHECK(got == expected);
  }
  std::vector<k::Index> ref(expected.size(), -1);
  k::ball_query_reference(ref.data(), queries.data(), m, points.data(), n, radius, kk);
  INFO(name << ": ball_query_reference");
  CHECK(ref == expected);
}

k::Pose pose_of(const Golden& g, const std::string& prefix) {
  const auto q = g.f32(prefix + ".q"), t = g.f32(prefix + ".t");
  k::Pose p;
  p.q = {q[0], q[1], q[2], q[3]};
  for (int c = 0; c < 3; ++c) p.t[c] = t[c];
  return p;
}

}  // namespace

TEST_CASE("golden full config: FPS 8192 -> 2048 -> 1024 -> 256 -> 64 matches PyTorch bit for bit") {
  const Golden g(data_path("golden_full.safetensors"));
  for (int t = 0; t < 4; ++t) {
    const std::string frame = "f" + std::to_string(t) + ".";
    if (g.has(frame + "preprocessed")) check_pyramid(g, frame);
  }
}

TEST_CASE("golden small config: FPS, every kNN table and the warps match PyTorch bit for bit") {
  const Golden g(data_path("golden_small.safetensors"));
  std::map<int, std::vector<std::vector<float>>> pyramid;  // frame -> xyz of levels -1..3
  for (int t = 0; t < 3; ++t) pyramid[t] = check_pyramid(g, "f" + std::to_string(t) + ".");
  auto lvl = [&](int t, int l) -> const std::vector<float>& {
    return pyramid.at(t)[static_cast<std::size_t>(l + 1)];
  };
  // The grouping of each pyramid level, from the config the file was written with.
  const nlohmann::json levels = nlohmann::json::parse(g.metadata("config")).at("levels");
  REQUIRE(levels.size() == 4);
  int tables = 0;
  for (int t = 0; t < 3; ++t) {
    const std::string f = "f" + std::to_string(t) + ".";
    for (int l = 0; l < 4; ++l) {
      const std::string L = std::to_string(l);
      // Pyramid grouping: centroids of level l into level l-1.
      const std::string group = f + "pyramid.l" + L + ".group_idx";
      const nlohmann::json& level = levels.at(static_cast<std::size_t>(l));
      if (level.at("grouping").get<std::string>() == "ball") {
        check_ball(group, lvl(t, l), lvl(t, l - 1), level.at("radius").get<float>(), g.i32(group),
                   g.shape(group)[1]);
      } else {
        REQUIRE(level.at("grouping").get<std::string>() == "knn");
        check_knn(group, lvl(t, l), lvl(t, l - 1), g.i32(group), g.shape(group)[1]);
      }
      ++tables;
      // Cost volume step 2: the source level into itself, unwarped (decision 5).
      const std::string self = f + "cv.l" + L + ".self_idx";
      if (g.has(self)) {
        check_knn(self, lvl(t, l), lvl(t, l), g.i32(self), g.shape(self)[1]);
        ++tables;
      }
      // Set upconv: level l into level l+1 of the same frame (decision 6).
      const std::string up = f + "up.l" + L + ".idx";
      if (g.has(up)) {
        check_knn(up, lvl(t, l), lvl(t, l + 1), g.i32(up), g.shape(up)[1]);
        ++tables;
      }
      // Cost volume step 1: the warped source level into the reference level (frame t-1).
      const std::string warped = f + "warped.l" + L, query = f + "cv.l" + L + ".query_idx";
      if (g.has(warped) && g.has(query)) {
        check_knn(query, g.f32(warped), lvl(t - 1, l), g.i32(query), g.shape(query)[1]);
        ++tables;
        // The warp itself: level l < 3 is warped by the pose of level l+1 (network.md).
        if (l < 3) {
          std::vector<float> ours(lvl(t, l).size());
          k::warp_points(ours.data(), lvl(t, l).data(), static_cast<int>(ours.size() / 3),
                         pose_of(g, f + "pose.l" + std::to_string(l + 1)));
          INFO("warp of " << warped);
          CHECK(ours == g.f32(warped));
        }
      }
    }
    // Coarse set abstraction: level-3 centroids into source level 2 (frame 1).
    if (g.has(f + "coarse.sa_idx")) {
      const std::string sa = f + "coarse.sa_idx";
      check_knn(sa, lvl(t, 3), lvl(t, 2), g.i32(sa), g.shape(sa)[1]);
      ++tables;
    }
    // Coarse cost volume (unwarped level 2) and relay (warped level 3 into reference level 3).
    if (g.has(f + "cv.coarse.query_idx")) {
      const std::string q = f + "cv.coarse.query_idx", s = f + "cv.coarse.self_idx";
      check_knn(q, lvl(t, 2), lvl(t - 1, 2), g.i32(q), g.shape(q)[1]);
      check_knn(s, lvl(t, 2), lvl(t, 2), g.i32(s), g.shape(s)[1]);
      tables += 2;
    }
    if (g.has(f + "relay.idx")) {
      check_knn(f + "relay.idx", g.f32(f + "warped.l3"), lvl(t - 1, 3), g.i32(f + "relay.idx"),
                g.shape(f + "relay.idx")[1]);
      ++tables;
    }
  }
  CHECK(tables >= 30);  // the file really held the tables this test means to check
}
