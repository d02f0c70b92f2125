// The scan-to-map refinement's steps (src/refine): SE(3) helpers, de-skew with a known motion,
// voxel downsampling, the voxel map (fit, bounds), registration recovering a known transform,
// degenerate scenes falling back, and the stage over a short sequence (thread independence,
// faults). Synthetic scenes: tests/refine/scene.hpp.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "refine/deskew.hpp"
#include "refine/downsample.hpp"
#include "refine/lie.hpp"
#include "refine/paged_array.hpp"
#include "refine/refiner.hpp"
#include "refine/registration.hpp"
#include "refine/stage.hpp"
#include "refine/voxel_map.hpp"
#include "scene.hpp"

namespace {

using dslo::RefineOptions;
using dslo::RefineStatus;
using dslo::refine::Vector6d;
namespace rt = dslo::refine::test;

constexpr double kPi = 3.14159265358979;

Vector6d twist(double wx, double wy, double wz, double vx, double vy, double vz) {
  Vector6d xi;
  xi << wx, wy, wz, vx, vy, vz;
  return xi;
}

double translation_error(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return (a.inverse() * b).translation().norm();
}
double rotation_error_deg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return dslo::refine::rotation_angle(a.inverse() * b) * 180 / kPi;
}

// xyz (n, 3) of a (n, 4) scan.
std::vector<float> xyz_of(const std::vector<float>& scan) {
  std::vector<float> out;
  for (std::size_t i = 0; i + 3 < scan.size(); i += 4)
    out.insert(out.end(), {scan[i], scan[i + 1], scan[i + 2]});
  return out;
}

}  // namespace

TEST_CASE("se3_exp and se3_log are inverse", "[refine]") {
  for (const Vector6d& xi : {twist(0, 0, 0, 1, 2, 3), twist(0.1, -0.2, 0.3, 1, -2, 0.5),
                             twist(1e-9, 0, 2e-9, 0.1, 0, 0), twist(0, 0, 2.5, 3, 0, 0)}) {
    const Eigen::Isometry3d T = dslo::refine::se3_exp(xi);
    CHECK((T.linear().transpose() * T.linear() - Eigen::Matrix3d::Identity()).norm() < 1e-12);
    CHECK((dslo::refine::se3_log(T) - xi).norm() < 1e-9);
  }
  // exp(xi / 2) twice is exp(xi): the de-skew's interpolation.
  const Vector6d xi = twist(0.05, 0.01, 0.2, 1.5, 0.2, 0.1);
  const Eigen::Isometry3d half = dslo::refine::se3_exp(0.5 * xi);
  CHECK(((half * half).matrix() - dslo::refine::se3_exp(xi).matrix()).norm() < 1e-12);
}

TEST_CASE("fast_atan2 and a point's scan time", "[refine][deskew]") {
  double worst = 0;
  for (int i = 0; i < 20000; ++i) {
    const double a = -kPi + 2 * kPi * (i + 0.37) / 20000;
    for (const double r : {0.5, 30.0}) {
      const float x = static_cast<float>(r * std::cos(a)), y = static_cast<float>(r * std::sin(a));
      worst = std::max(worst, std::abs(std::remainder(
                                  dslo::refine::fast_atan2(y, x) - std::atan2(y, x), 2 * kPi)));
    }
  }
  CHECK(worst < 2e-5);
  CHECK(dslo::refine::fast_atan2(0.f, 0.f) == 0.f);
  // Clockwise from behind: left at -1/4, forward at 0, right at +1/4 of a revolution.
  using dslo::refine::scan_time;
  CHECK(scan_time(1, 0, true, 0) == Approx(0).margin(1e-6));
  CHECK(scan_time(0, 1, true, 0) == Approx(-0.25).margin(1e-5));
  CHECK(scan_time(0, -1, true, 0) == Approx(0.25).margin(1e-5));
  CHECK(scan_time(0, 1, false, 0) == Approx(0.25).margin(1e-5));
  CHECK(scan_time(-1, 1e-4f, true, 0) == Approx(-0.5).margin(1e-4));
  CHECK(scan_time(-1, -1e-4f, true, 0) == Approx(0.5).margin(1e-4));
  // A reference azimuth of pi/2 (left): left is 0, forward is a quarter turn later.
  CHECK(scan_time(0, 1, true, static_cast<float>(kPi / 2)) == Approx(0).margin(1e-5));
  CHECK(scan_time(1, 0, true, static_cast<float>(kPi / 2)) == Approx(0.25).margin(1e-5));
  for (int i = 0; i < 1000; ++i) {
    const float a = static_cast<float>(-7 + 14 * i / 1000.0);
    const float s = scan_time(std::cos(a), std::sin(a), i % 2 == 0, 0.3f);
    CHECK((s >= -0.5f && s < 0.5f));
  }
}

TEST_CASE("de-skew undoes a known motion during the sweep", "[refine][deskew]") {
  const rt::Scene scene = rt::street();
  const Eigen::Isometry3d P0 = rt::sensor_pose(10, 0.5, 0.1);
  rt::SensorModel sensor;
  sensor.noise = 0;
  // 2 m a revolution forward (20 m/s at 10 Hz), a little sideways and up, turning 6 deg.
  const Vector6d xi = twist(0.01, -0.005, 0.105, 2.0, 0.15, 0.05);
  std::vector<float> truth;
  const std::vector<float> raw = rt::scan(
      scene, sensor, [&](double s) { return P0 * dslo::refine::se3_exp(s * xi); }, 1, &truth);
  std::vector<float> xyz = xyz_of(raw);
  const int n = static_cast<int>(xyz.size() / 3);
  REQUIRE(n > 20000);
  auto worst_error = [&](const std::vector<float>& p) {
    double worst = 0;
    for (std::size_t i = 0; i < p.size(); ++i)
      worst = std::max(worst, static_cast<double>(std::abs(p[i] - truth[i])));
    return worst;
  };
  const double before = worst_error(xyz);
  dslo::refine::Deskewer deskew;
  deskew.set_motion(dslo::refine::se3_exp(xi), true, 0.0);
  deskew.apply(xyz.data(), n);
  const double after = worst_error(xyz);
  INFO("worst coordinate error before " << before << " m, after " << after << " m");
  CHECK(before > 0.9);  // half a revolution's motion at the seam
  CHECK(after < 0.01);  // the table's time steps (1/1024 revolution) and float rounding
  // The wrong spin direction makes it worse, not better.
  std::vector<float> wrong = xyz_of(raw);
  deskew.set_motion(dslo::refine::se3_exp(xi), false, 0.0);
  deskew.apply(wrong.data(), n);
  CHECK(worst_error(wrong) > before);
}

TEST_CASE("voxel downsampling: centroids in first-appearance order, range filter, capacity",
          "[refine][downsample]") {
  std::vector<float> pts;  // stride 4
  std::uint64_t state = 99;
  auto uniform = [&state]() {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(state >> 11) / static_cast<double>(1ull << 53);
  };
  for (int i = 0; i < 5000; ++i) {
    pts.insert(pts.end(),
               {static_cast<float>(-10 + 20 * uniform()), static_cast<float>(-10 + 20 * uniform()),
                static_cast<float>(-2 + 4 * uniform()), 1.f});
  }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  pts.insert(pts.end(), {nan, 1, 1, 0, 1, inf, 1, 0, 0.1f, 0.1f, 0.1f, 0, 200, 0, 0, 0});
  const std::size_t count = pts.size() / 4;
  // Reference: std::map on the voxel coordinates, order of the first point.
  std::map<std::tuple<long, long, long>, int> order;
  std::vector<Eigen::Vector3d> sum;
  std::vector<int> cnt;
  std::size_t in_range = 0;
  for (std::size_t i = 0; i < count; ++i) {
    const Eigen::Vector3d p(pts[4 * i], pts[4 * i + 1], pts[4 * i + 2]);
    if (!p.allFinite() || p.norm() < 1.0 || p.norm() > 100.0) continue;
    ++in_range;
    const auto key = std::make_tuple(static_cast<long>(std::floor(p.x() / 0.5)),
                                     static_cast<long>(std::floor(p.y() / 0.5)),
                                     static_cast<long>(std::floor(p.z() / 0.5)));
    auto [it, fresh] = order.emplace(key, static_cast<int>(sum.size()));
    if (fresh) {
      sum.emplace_back(Eigen::Vector3d::Zero());
      cnt.push_back(0);
    }
    sum[static_cast<std::size_t>(it->second)] += p;
    ++cnt[static_cast<std::size_t>(it->second)];
  }
  dslo::refine::VoxelDownsampler grid;
  grid.reserve(10000);
  std::vector<float> out(3 * 10000);
  const int m = grid.downsample(out.data(), pts.data(), count, 4, 0.5, 1.0, 100.0);
  REQUIRE(m == static_cast<int>(sum.size()));
  CHECK(grid.points_in_range() == in_range);
  CHECK(in_range < count - 4);  // the NaN, the inf, the near and the far point, and more
  for (int v = 0; v < m; ++v) {
    const Eigen::Vector3d c = sum[static_cast<std::size_t>(v)] / cnt[static_cast<std::size_t>(v)];
    for (int a = 0; a < 3; ++a) CHECK(out[3 * static_cast<std::size_t>(v) + a] == Approx(c(a)));
  }
  // Twice: the same (the index is cleared between calls).
  std::vector<float> again(out.size());
  CHECK(grid.downsample(again.data(), pts.data(), count, 4, 0.5, 1.0, 100.0) == m);
  CHECK(std::equal(out.begin(), out.begin() + 3 * m, again.begin()));
  // A small capacity: at most that many voxels, the first ones.
  dslo::refine::VoxelDownsampler small;
  small.reserve(50);
  std::vector<float> few(3 * 50);
  CHECK(small.downsample(few.data(), pts.data(), count, 4, 0.5, 1.0, 100.0) == 50);
}

TEST_CASE("voxel map: a plane is fitted, a line or a few points are not matched", "[refine][map]") {
  dslo::refine::VoxelMapOptions o;
  o.voxel = 1.0;
  o.capacity = 64;
  o.max_points_per_voxel = 1000;
  dslo::refine::VoxelMap map;
  map.allocate(o);
  std::vector<float> pts;
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 10; ++j)  // the plane z = 0.3 within voxel (0, 0, 0)
      pts.insert(pts.end(), {0.05f + 0.1f * i, 0.05f + 0.1f * j, 0.3f});
  for (int i = 0; i < 10; ++i)  // a vertical line at (3.5, 0.5) within voxel (3, 0, 0)
    pts.insert(pts.end(), {3.5f, 0.5f, 0.05f + 0.1f * i});
  map.insert(pts.data(), static_cast<int>(pts.size() / 3), Eigen::Isometry3d::Identity(), 1);
  CHECK(map.size() == 2);
  const auto* plane = map.find(Eigen::Vector3d(0.5, 0.5, 0.5));
  REQUIRE(plane != nullptr);
  CHECK(plane->valid);
  CHECK(plane->mean[2] == Approx(0.3));
  CHECK(std::abs(double{plane->normal[2]}) == Approx(1.0));
  CHECK(double{plane->weight} == Approx(1 / (o.plane_noise * o.plane_noise)));
  // A line (a pole, or a single scan line on the ground): no normal, not matched.
  const auto* line = map.find(Eigen::Vector3d(3.2, 0.1, 0.9));
  REQUIRE(line != nullptr);
  CHECK(!line->valid);
  CHECK(map.find(Eigen::Vector3d(1.5, 0.5, 0.5)) == nullptr);
  // Too few points: not matched.
  const float few[] = {7.1f, 0.2f, 0.2f, 7.2f, 0.4f, 0.2f};
  map.insert(few, 2, Eigen::Isometry3d::Identity(), 1);
  REQUIRE(map.find(Eigen::Vector3d(7.5, 0.5, 0.5)) != nullptr);
  CHECK(!map.find(Eigen::Vector3d(7.5, 0.5, 0.5))->valid);
  // Pruning keeps what is near, in order, and the index still finds it.
  CHECK(map.size() == 3);
  map.prune(Eigen::Vector3d(0, 0, 0), 3.0);
  CHECK(map.size() == 1);
  CHECK(map.find(Eigen::Vector3d(0.5, 0.5, 0.5)) != nullptr);
  CHECK(map.find(Eigen::Vector3d(3.5, 0.5, 0.5)) == nullptr);
}

TEST_CASE("PagedArray: zeroed, writable, moved without a copy", "[refine][map]") {
  using dslo::refine::PagedArray;
  struct Plain {
    double a[3];
    std::int32_t b;
  };
  PagedArray<Plain> big(1 << 18);  // 8 MB: anonymous pages, zero until written
  REQUIRE(big.size() == std::size_t{1} << 18);
  bool zero = true;
  for (std::size_t i = 0; i < big.size(); i += 4099)
    zero = zero && big[i].a[0] == 0 && big[i].a[2] == 0 && big[i].b == 0;
  CHECK(zero);
  big[12345].b = 7;
  big[big.size() - 1].a[1] = 2.5;
  const Plain* where = big.data();
  PagedArray<Plain> moved(std::move(big));
  CHECK(moved.data() == where);  // the pages themselves moved
  CHECK(big.size() == 0);        // NOLINT(bugprone-use-after-move): a moved-from array is empty
  CHECK(big.data() == nullptr);  // NOLINT(bugprone-use-after-move)
  CHECK(moved[12345].b == 7);
  CHECK(moved[moved.size() - 1].a[1] == 2.5);
  PagedArray<float> small(3);
  CHECK(small.end() - small.begin() == 3);
  small = PagedArray<float>(5);  // move assignment frees the old pages
  CHECK(small.size() == 5);
  CHECK(PagedArray<int>().data() == nullptr);
}

TEST_CASE("voxel map stays bounded over 10 000 frames", "[refine][map]") {
  dslo::refine::VoxelMapOptions o;
  o.capacity = 3000;
  dslo::refine::VoxelMap map;
  map.allocate(o);
  const std::size_t bytes = map.memory_bytes();
  std::vector<float> pts(3 * 500);
  std::uint64_t state = 5;
  auto uniform = [&state]() {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<float>(static_cast<double>(state >> 11) / static_cast<double>(1ull << 53));
  };
  int largest = 0;
  for (int frame = 0; frame < 10000; ++frame) {
    for (std::size_t i = 0; i < pts.size(); i += 3) {  // a 60 m x 60 m patch around the sensor
      pts[i] = -30 + 60 * uniform();
      pts[i + 1] = -30 + 60 * uniform();
      pts[i + 2] = uniform();
    }
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = Eigen::Vector3d(2.0 * frame, 0, 0);  // 20 km in all
    if (frame % 5 == 0) map.prune(T.translation(), 40.0);
    map.insert(pts.data(), static_cast<int>(pts.size() / 3), T, 1);
    largest = std::max(largest, map.size());
  }
  CHECK(largest <= o.capacity);
  CHECK(map.memory_bytes() == bytes);
  CHECK(map.dropped_points() > 0);  // the pool did fill: new voxels were refused, not allocated
}

namespace {

// The map of the scans at poses[0..k) (ground-truth poses, no motion during the sweep), in the
// frame of the first (as the stage keeps it: the scene's own grid would put its ground on a
// voxel boundary).
void build_map(dslo::refine::VoxelMap& map, const rt::Scene& scene,
               const std::vector<Eigen::Isometry3d>& poses, const rt::SensorModel& sensor) {
  const Eigen::Isometry3d world = poses[0].inverse();
  dslo::refine::VoxelDownsampler grid;
  grid.reserve(1 << 16);
  std::vector<float> ds(3 << 16);
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const std::vector<float> raw = rt::scan(
        scene, sensor, [&](double) { return poses[k]; }, 10 + k);
    const int m = grid.downsample(ds.data(), raw.data(), raw.size() / 4, 4, 0.5, 2.0, 100.0);
    map.insert(ds.data(), m, world * poses[k], 1);
  }
}

struct Registered {
  dslo::refine::RegistrationResult result;
  int points;
};

// The scan at `truth` registered from `prior`; both relative to `origin` (the map's frame).
Registered register_scan(const dslo::refine::VoxelMap& map, const rt::Scene& scene,
                         const Eigen::Isometry3d& origin, const Eigen::Isometry3d& truth,
                         const Eigen::Isometry3d& prior, const rt::SensorModel& sensor,
                         int threads = 1) {
  const Eigen::Isometry3d at = origin * truth;
  const std::vector<float> raw = rt::scan(
      scene, sensor, [&](double) { return at; }, 77);
  dslo::refine::VoxelDownsampler grid, source;
  grid.reserve(1 << 16);
  source.reserve(1 << 16);
  std::vector<float> ds(3 << 16), src(3 << 16);
  const int m = grid.downsample(ds.data(), raw.data(), raw.size() / 4, 4, 0.5, 2.0, 100.0);
  const int n =
      source.downsample(src.data(), ds.data(), static_cast<std::size_t>(m), 3, 1.0, 0, 1e9);
  dslo::refine::Registration reg;
  reg.reserve(n);
  dslo::refine::RegistrationParams p;
  p.gate = 1.0;
  p.kernel = 0.33;
  p.num_threads = threads;
  return {reg.run(map, src.data(), n, prior, p), n};
}

dslo::refine::VoxelMap make_map() {
  dslo::refine::VoxelMap map;
  dslo::refine::VoxelMapOptions o;
  map.allocate(o);
  return map;
}

}  // namespace

TEST_CASE("registration recovers a known transform from a perturbed prior", "[refine][register]") {
  const rt::Scene scene = rt::street();
  rt::SensorModel sensor;
  dslo::refine::VoxelMap map = make_map();
  const Eigen::Isometry3d origin = rt::sensor_pose(0, 0, 0);
  build_map(map, scene, {origin, rt::sensor_pose(1, 0.05, 0.01)}, sensor);
  const Eigen::Isometry3d truth = origin.inverse() * rt::sensor_pose(2.1, 0.1, 0.025);
  const Eigen::Isometry3d prior =
      truth * dslo::refine::se3_exp(twist(0.004, -0.003, 0.025, 0.3, -0.25, 0.08));
  const Registered r = register_scan(map, scene, origin, truth, prior, sensor);
  INFO("prior off by " << translation_error(prior, truth) << " m, "
                       << rotation_error_deg(prior, truth) << " deg; result off by "
                       << translation_error(r.result.T, truth) << " m, "
                       << rotation_error_deg(r.result.T, truth) << " deg after "
                       << r.result.iterations << " iterations, " << r.result.matched << " of "
                       << r.points << " matched, condition " << r.result.condition);
  CHECK(r.result.converged);
  CHECK(translation_error(r.result.T, truth) < 0.01);
  CHECK(rotation_error_deg(r.result.T, truth) < 0.02);
  CHECK(r.result.condition > 10 * RefineOptions{}.min_condition);
  // At the right pose most matches lie on their plane (what compares two starts' results).
  CHECK(r.result.inliers <= r.result.matched);
  CHECK(r.result.inliers > 0.8 * r.result.matched);
  // Thread count independent, bit for bit.
  const Registered two = register_scan(map, scene, origin, truth, prior, sensor, 2);
  CHECK(two.result.T.matrix() == r.result.T.matrix());
  CHECK(two.result.iterations == r.result.iterations);
}

TEST_CASE("degenerate scenes are detected: a tunnel, an empty highway", "[refine][register]") {
  rt::SensorModel sensor;
  const RefineOptions defaults;
  for (const bool tunnel : {true, false}) {
    for (const int scans : {1, 3, 10}) {  // a young map and a full one
      const rt::Scene scene = tunnel ? rt::tunnel() : rt::empty_plane();
      dslo::refine::VoxelMap map = make_map();
      std::vector<Eigen::Isometry3d> poses;
      for (int k = 0; k < scans; ++k) poses.push_back(rt::sensor_pose(-k, 0, 0));
      build_map(map, scene, poses, sensor);
      const Eigen::Isometry3d truth = rt::sensor_pose(1.0, 0.0, 0.0);
      const Eigen::Isometry3d prior = truth * dslo::refine::se3_exp(twist(0, 0, 0, 0.4, 0, 0));
      const Registered r = register_scan(map, scene, poses[0], truth, prior, sensor);
      INFO((tunnel ? "tunnel" : "plane")
           << ", map of " << scans << " scans: condition " << r.result.condition << ", weakest "
           << r.result.weakest.transpose());
      CHECK(r.result.matched > 100);
      CHECK(r.result.condition < defaults.min_condition);
      // The weakest direction: along the tunnel; in the plane, a translation or the yaw.
      const auto& w = r.result.weakest;
      if (tunnel) CHECK(std::abs(w(3)) > 0.9);
      if (!tunnel) CHECK(std::abs(w(2)) + std::abs(w(3)) + std::abs(w(4)) > 0.9);
    }
  }
}

namespace {

// A drive along the street: 10 m/s, a gentle turn, motion during each sweep; the prior is the
// true motion with a network-like error (2 cm, 0.15 deg a frame, biased).
struct Drive {
  std::vector<std::vector<float>> scans;
  std::vector<Eigen::Isometry3d> truth;  // sensor poses at s = 0, in the first one's frame
  std::vector<Eigen::Isometry3d> prior;  // motion since the previous frame
};

// Speed 10-20 m/s and a weaving heading (up to 5 deg a revolution), so that the skew of a
// sweep changes from frame to frame; `distorted` false: instantaneous scans (as simulated ones);
// `weave` scales the changes of speed and heading (0: a straight drive at 15 m/s).
Drive drive(int frames, bool distorted = true, double weave = 1.0) {
  Drive d;
  const rt::Scene scene = rt::street();
  rt::SensorModel sensor;
  sensor.columns = 720;
  Eigen::Isometry3d Pk = rt::sensor_pose(-40, 0.3, 0.0);
  const Eigen::Isometry3d start = Pk;
  for (int k = 0; k < frames; ++k) {
    // The motion of revolution k (a revolution = a frame).
    const Vector6d xi =
        twist(0, 0, weave * 0.05 * std::sin(0.2 * k), 1.5 + weave * 0.3 * std::sin(0.2 * k), 0, 0);
    if (k > 0) Pk = Pk * dslo::refine::se3_exp(xi);
    d.truth.push_back(start.inverse() * Pk);
    d.scans.push_back(rt::scan(
        scene, sensor,
        [&](double s) {
          return distorted ? Eigen::Isometry3d(Pk * dslo::refine::se3_exp(s * xi)) : Pk;
        },
        100 + k));
    const Eigen::Isometry3d noise = dslo::refine::se3_exp(
        twist(0.001 * std::sin(k), 0.0005, 0.0026, 0.02 * std::cos(0.7 * k), 0.01, 0.005));
    d.prior.push_back(dslo::refine::se3_exp(xi) * noise);
  }
  return d;
}

std::vector<dslo::refine::RefineResult> run(const Drive& d, const RefineOptions& o, int threads) {
  dslo::refine::Refiner refiner(o, threads);
  std::vector<dslo::refine::RefineResult> out;
  for (std::size_t k = 0; k < d.scans.size(); ++k)
    out.push_back(refiner.process(d.scans[k].data(), d.scans[k].size() / 4, 4, d.prior[k], 1.0));
  return out;
}

}  // namespace

TEST_CASE("the stage over a drive: refined beats the prior, de-skew helps, threads agree",
          "[refine][stage]") {
  const Drive d = drive(24);
  RefineOptions o;
  o.enabled = true;
  const auto refined = run(d, o, 1);
  CHECK(refined[0].status == RefineStatus::kMapStarted);
  Eigen::Isometry3d dead_reckoning = Eigen::Isometry3d::Identity();
  for (std::size_t k = 1; k < refined.size(); ++k) {
    INFO("frame " << k << ": " << dslo::to_string(refined[k].status) << ", condition "
                  << refined[k].condition);
    CHECK(refined[k].status == RefineStatus::kApplied);
    dead_reckoning = dead_reckoning * d.prior[k];
  }
  const Eigen::Isometry3d& last = refined.back().T_world_cur;
  INFO("end: prior alone off by " << translation_error(dead_reckoning, d.truth.back()) << " m, "
                                  << rotation_error_deg(dead_reckoning, d.truth.back())
                                  << " deg; refined off by "
                                  << translation_error(last, d.truth.back()) << " m, "
                                  << rotation_error_deg(last, d.truth.back()) << " deg");
  CHECK(translation_error(dead_reckoning, d.truth.back()) > 0.5);
  // Most of what is left is the second frame's, registered to a map of one scan.
  CHECK(translation_error(last, d.truth.back()) < 0.05);
  CHECK(rotation_error_deg(last, d.truth.back()) < 0.1);

  RefineOptions no_deskew = o;
  no_deskew.deskew = false;
  const auto skewed = run(d, no_deskew, 1);
  double with = 0, without = 0;
  for (std::size_t k = 1; k < refined.size(); ++k) {
    with += translation_error(refined[k].T_world_cur, d.truth[k]);
    without += translation_error(skewed[k].T_world_cur, d.truth[k]);
  }
  INFO("mean position error with de-skew " << with / 23 << " m, without " << without / 23);
  CHECK(with < 0.5 * without);

  const auto two = run(d, o, 2);
  for (std::size_t k = 0; k < refined.size(); ++k)
    CHECK(two[k].T_world_cur.matrix() == refined[k].T_world_cur.matrix());
}

TEST_CASE("faults fall back to the prior, leave the map alone, never a NaN", "[refine][stage]") {
  const Drive d = drive(6);
  RefineOptions o;
  o.enabled = true;
  o.max_fallbacks = 3;
  dslo::refine::Refiner refiner(o, 1);
  for (int k = 0; k < 3; ++k)
    refiner.process(d.scans[k].data(), d.scans[k].size() / 4, 4, d.prior[k], 1.0);

  // A NaN prior: registered from constant velocity instead, and flagged so.
  Eigen::Isometry3d bad = d.prior[3];
  bad.translation().x() = std::numeric_limits<double>::quiet_NaN();
  auto r = refiner.process(d.scans[3].data(), d.scans[3].size() / 4, 4, bad, 1.0);
  CHECK(r.status == RefineStatus::kApplied);
  CHECK(r.constant_velocity);
  CHECK(translation_error(r.T_world_cur, d.truth[3]) < 0.1);
  const int voxels = refiner.map().size();

  // An empty scan, one with nothing but NaN, and another empty one: fallbacks that leave the
  // map alone (the third in a row has nothing to restart a map from).
  const std::vector<float> nans(400, std::numeric_limits<float>::quiet_NaN());
  for (int k = 0; k < 3; ++k) {
    r = k == 1 ? refiner.process(nans.data(), 100, 4, d.prior[4], 1.0)
               : refiner.process(nullptr, 0, 4, d.prior[4], 1.0);
    CHECK(r.status == RefineStatus::kTooFewPoints);
    CHECK(r.T_world_cur.matrix().allFinite());
    CHECK(refiner.map().size() == voxels);
  }

  // A prior far off (a silent jump if believed): the registration's correction is bounded.
  RefineOptions tight = o;
  tight.max_correction = 0.05;
  tight.max_fallbacks = 2;
  dslo::refine::Refiner strict(tight, 1);
  strict.process(d.scans[0].data(), d.scans[0].size() / 4, 4, d.prior[0], 1.0);
  const Eigen::Isometry3d off = d.prior[1] * dslo::refine::se3_exp(twist(0, 0, 0, 0.3, 0, 0));
  r = strict.process(d.scans[1].data(), d.scans[1].size() / 4, 4, off, 1.0);
  CHECK(r.status == RefineStatus::kLargeCorrection);
  CHECK(r.correction.matrix() == Eigen::Isometry3d::Identity().matrix());
  // The second fallback in a row restarts the map from the scan at the prior's pose.
  r = strict.process(d.scans[2].data(), d.scans[2].size() / 4, 4, off, 1.0);
  CHECK(r.status == RefineStatus::kMapRestarted);
  CHECK(strict.map().size() > 0);

  // Options out of range are refused.
  RefineOptions wrong = o;
  wrong.scan_voxel = 0;
  CHECK_THROWS(dslo::refine::Refiner(wrong, 1));
}

TEST_CASE("a prior that fails over a gap is retried from constant velocity", "[refine][stage]") {
  // Over dropped frames the network's prior can be off by most of the threshold: too close to
  // constant velocity for both starts to be compared, too far to register (here: a correction
  // larger than allowed). Constant velocity, 0.1 m or more from the prior, is the retry.
  const Drive d = drive(7);
  RefineOptions o;
  o.enabled = true;
  o.min_threshold = 0.3;
  o.max_correction = 0.2;
  dslo::refine::Refiner refiner(o, 1);
  dslo::refine::RefineResult before;
  for (int k = 0; k < 5; ++k)
    before = refiner.process(d.scans[k].data(), d.scans[k].size() / 4, 4, d.prior[k], 1.0);
  const double threshold = refiner.threshold();
  REQUIRE(threshold > 0.5);
  // Frame 5 dropped: frame 6 comes two revolutions after frame 4, its prior 0.45 m off.
  const Eigen::Isometry3d truth_motion = d.truth[4].inverse() * d.truth[6];
  const Eigen::Isometry3d prior = truth_motion * dslo::refine::se3_exp(twist(0, 0, 0, 0.45, 0, 0));
  const auto r = refiner.process(d.scans[6].data(), d.scans[6].size() / 4, 4, prior, 2.0);
  INFO(dslo::to_string(r.status) << " after " << r.attempts << " attempts; threshold " << threshold
                                 << " m; off by " << translation_error(r.T_world_cur, d.truth[6])
                                 << " m, frame 4 off by "
                                 << translation_error(before.T_world_cur, d.truth[4]) << " m");
  CHECK(r.status == RefineStatus::kApplied);
  CHECK(r.constant_velocity);
  CHECK(r.attempts == 2);
  // Within 5 cm of the frame before the gap (the prior: 0.45 m off; a registration at the
  // widest threshold is a little less precise).
  CHECK(translation_error(r.T_world_cur, d.truth[6]) <
        translation_error(before.T_world_cur, d.truth[4]) + 0.05);
}

TEST_CASE("a fallback keeps a prior near constant velocity, not one that departs from it",
          "[refine][stage]") {
  // A scan that does not register (here: empty) on a straight drive, where constant velocity has
  // been predicting within centimetres. A network that failed on the same scan can be degrees
  // off and still within what a vehicle can do over a revolution (2.9 deg at 10 Hz): such a
  // prior departs from constant velocity by more than either's recent error, and the fallback
  // takes constant velocity; a prior within those errors is kept.
  const Drive d = drive(41, false, 0.0);
  RefineOptions o;
  o.enabled = true;
  o.deskew = false;
  for (const double deg : {0.05, 2.0, -2.5}) {
    dslo::refine::Refiner refiner(o, 1);
    dslo::refine::RefineResult before;
    for (int k = 0; k < 40; ++k)
      before = refiner.process(d.scans[k].data(), d.scans[k].size() / 4, 4, d.prior[k], 1.0);
    REQUIRE(before.status == RefineStatus::kApplied);
    const Eigen::Isometry3d cv = refiner.constant_velocity(1.0);
    const Eigen::Isometry3d prior =
        cv * dslo::refine::se3_exp(twist(0, 0, deg * kPi / 180, 0, 0, 0));
    const auto r = refiner.process(nullptr, 0, 4, prior, 1.0);
    INFO("the prior " << deg << " deg from constant velocity; threshold " << r.threshold << " m");
    CHECK(r.status == RefineStatus::kTooFewPoints);
    const bool departs = std::abs(deg) > 1.0;
    CHECK(r.constant_velocity == departs);
    CHECK(rotation_error_deg(r.T_prev_cur, departs ? cv : prior) < 1e-4);
    CHECK(translation_error(r.T_prev_cur, departs ? cv : prior) < 1e-6);
  }
}

TEST_CASE("de-skew decided from the data: on for skewed scans, off for instantaneous ones",
          "[refine][stage]") {
  for (const bool distorted : {true, false}) {
    const Drive d = drive(24, distorted);
    RefineOptions o;
    o.enabled = true;
    o.deskew_trial_frames = 5;
    dslo::refine::Stage stage(o, 1);
    CHECK(stage.deciding());
    Eigen::Isometry3d reported = Eigen::Isometry3d::Identity();
    for (std::size_t k = 0; k < d.scans.size(); ++k) {
      const auto r = stage.process(d.scans[k].data(), d.scans[k].size() / 4, 4, d.prior[k], 1.0);
      if (k == 0) continue;
      INFO((distorted ? "skewed" : "instantaneous")
           << " scans, frame " << k << ": " << dslo::to_string(r.status));
      CHECK(r.status == RefineStatus::kApplied);
      // Continuous through the decision: each reported motion is the truth's, within 5 cm.
      const Eigen::Isometry3d truth_motion = d.truth[k - 1].inverse() * d.truth[k];
      CHECK(translation_error(r.T_prev_cur, truth_motion) < 0.05);
      CHECK(translation_error(reported.inverse() * r.T_world_cur, r.T_prev_cur) < 1e-9);
      reported = r.T_world_cur;
      if (k > 6) CHECK(r.deskewed == distorted);
    }
    CHECK_FALSE(stage.deciding());
    CHECK(stage.deskews() == distorted);
    // Against always de-skewing: the same poses for skewed scans (the trial changes nothing
    // the de-skewing refiner does), better ones for instantaneous scans.
    const auto always = run(d, o, 1);
    const double stage_error = translation_error(reported, d.truth.back());
    const double always_error = translation_error(always.back().T_world_cur, d.truth.back());
    INFO("end off by " << stage_error << " m; always de-skewing: " << always_error << " m");
    if (distorted) CHECK(reported.matrix() == always.back().T_world_cur.matrix());
    if (!distorted) CHECK(stage_error < 0.7 * always_error);
  }
  // A sensor that does not move gives no evidence: after deskew_trial_max_frames frames the
  // trial ends with de-skewing on, as asked.
  {
    const Drive d = drive(1);
    RefineOptions o;
    o.enabled = true;
    o.deskew_trial_max_frames = 4;
    dslo::refine::Stage stage(o, 1);
    for (int k = 0; k < 4; ++k) {
      CHECK(stage.deciding());
      stage.process(d.scans[0].data(), d.scans[0].size() / 4, 4, Eigen::Isometry3d::Identity(), 1);
    }
    CHECK_FALSE(stage.deciding());
    CHECK(stage.deskews());
  }
  // deskew off, or deskew_auto off: nothing to decide.
  RefineOptions fixed;
  fixed.enabled = true;
  fixed.deskew_auto = false;
  CHECK_FALSE(dslo::refine::Stage(fixed, 1).deciding());
  fixed.deskew_auto = true;
  fixed.deskew = false;
  CHECK_FALSE(dslo::refine::Stage(fixed, 1).deciding());
  fixed.deskew_trial_frames = 0;
  CHECK_THROWS(dslo::refine::Stage(fixed, 1));
}

TEST_CASE("a tunnel falls back to the prior with kDegenerate", "[refine][stage]") {
  const rt::Scene scene = rt::tunnel();
  rt::SensorModel sensor;
  sensor.columns = 720;
  RefineOptions o;
  o.enabled = true;
  o.deskew = false;
  dslo::refine::Refiner refiner(o, 1);
  Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
  step.translation().x() = 1.0;
  for (int k = 0; k < 4; ++k) {
    const Eigen::Isometry3d P = rt::sensor_pose(k, 0, 0);
    const auto raw = rt::scan(
        scene, sensor, [&](double) { return P; }, 5 + k);
    const auto r = refiner.process(raw.data(), raw.size() / 4, 4, step, 1.0);
    if (k == 0) continue;
    INFO("frame " << k << ": " << dslo::to_string(r.status) << ", condition " << r.condition);
    // Degenerate, and the third in a row restarts the map here (it fell behind).
    CHECK(r.status ==
          (k < o.max_fallbacks ? RefineStatus::kDegenerate : RefineStatus::kMapRestarted));
    CHECK(r.condition < o.min_condition);
    CHECK(r.T_world_cur.translation().x() == Approx(k));  // the prior's pose
  }
}

TEST_CASE(
    "a start degrees off in yaw: the wrong minimum is caught by its inliers, the yaw "
    "search finds the right one",
    "[refine][stage]") {
  // A prior a few degrees off in yaw (a turn across dropped frames, constant velocity through
  // it) converges into a wrong minimum that passes every other check: the ground keeps most of
  // its inliers. 22 frames first, so that the inliers' recent mean is settled.
  const Drive d = drive(24, false);
  const int k = 22;
  auto refine_off_by = [&](double deg, const RefineOptions& o) {
    dslo::refine::Refiner refiner(o, 1);
    for (int j = 0; j < k; ++j)
      refiner.process(d.scans[j].data(), d.scans[j].size() / 4, 4, d.prior[j], 1.0);
    const Eigen::Isometry3d prior = d.truth[k - 1].inverse() * d.truth[k] *
                                    dslo::refine::se3_exp(twist(0, 0, deg * kPi / 180, 0, 0, 0));
    const int voxels = refiner.map().size();
    auto r = refiner.process(d.scans[k].data(), d.scans[k].size() / 4, 4, prior, 1.0, true);
    if (dslo::is_fallback(r.status)) CHECK(refiner.map().size() == voxels);
    return r;
  };
  RefineOptions o;
  o.enabled = true;
  o.deskew = false;
  REQUIRE(o.yaw_search_steps > 0);  // on by default
  RefineOptions no_search = o;
  no_search.yaw_search_steps = 0;
  for (const double deg : {4.0, 5.0, -5.0}) {
    INFO("the prior " << deg << " deg off in yaw");
    const auto wrong = refine_off_by(deg, no_search);
    CHECK(wrong.status == RefineStatus::kApplied);  // what the search is for
    CHECK(rotation_error_deg(wrong.T_world_cur, d.truth[k]) > 2);
    const auto r = refine_off_by(deg, o);
    INFO(dslo::to_string(r.status) << " after " << r.attempts << " attempts, " << r.inliers
                                   << " inliers against " << wrong.inliers);
    CHECK(r.status == RefineStatus::kApplied);
    CHECK(r.yaw_searched);
    CHECK(r.inliers > wrong.inliers);
    CHECK(translation_error(r.T_world_cur, d.truth[k]) < 0.05);
    CHECK(rotation_error_deg(r.T_world_cur, d.truth[k]) < 0.2);
    // The correction is measured from the prior, so it stays bounded by max_correction_angle.
    CHECK(std::abs(dslo::refine::rotation_angle(r.correction) * 180 / kPi - std::abs(deg)) < 0.5);
  }
  // Without the search and with min_inlier_ratio set (off by default), a registration whose
  // inliers fall below that fraction of their recent mean is refused: the prior's pose, the map
  // unchanged.
  // (One start: the threshold fixed, so that no retry at a wider one reports its own verdict.)
  RefineOptions strict = no_search;
  strict.min_inlier_ratio = 0.84;
  strict.search_inlier_ratio = 0.84;
  strict.min_threshold = strict.initial_threshold = strict.max_threshold = 0.5;
  const auto refused = refine_off_by(5.0, strict);
  CHECK(refused.attempts == 1);
  CHECK(refused.status == RefineStatus::kFewInliers);
  CHECK(std::string(dslo::to_string(refused.status)) == "few_inliers");
  // The search's options are checked.
  RefineOptions wrong_options = o;
  wrong_options.yaw_search_steps = 9;
  CHECK_THROWS(dslo::refine::Refiner(wrong_options, 1));
  wrong_options = o;
  wrong_options.search_inlier_ratio = 1.5;  // above 1
  CHECK_THROWS(dslo::refine::Refiner(wrong_options, 1));
}
