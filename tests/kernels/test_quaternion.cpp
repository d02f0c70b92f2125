// Quaternion algebra, warps and pose composition.
#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <cmath>
#include <vector>

#include "kernels/quaternion.hpp"
#include "test_util.hpp"

namespace k = dslo::kernels;

namespace {

k::Quaternion random_unit(std::uint32_t seed) {
  const auto v = k::test::random_values(4, seed);
  return k::quat_normalize({v[0], v[1], v[2], v[3]});
}

k::Pose random_pose(std::uint32_t seed) {
  k::Pose p;
  p.q = random_unit(seed);
  const auto t = k::test::random_values(3, seed + 100, 2.f);
  for (int c = 0; c < 3; ++c) p.t[c] = t[c];
  return p;
}

}  // namespace

TEST_CASE("quaternion product follows the Hamilton rules") {
  const k::Quaternion i{0, 1, 0, 0}, j{0, 0, 1, 0}, kq{0, 0, 0, 1};
  const auto ij = k::quat_multiply(i, j);
  CHECK((ij.w == 0.f && ij.x == 0.f && ij.y == 0.f && ij.z == 1.f));
  const auto ji = k::quat_multiply(j, i);
  CHECK(ji.z == -1.f);
  const auto kk = k::quat_multiply(kq, kq);
  CHECK(kk.w == -1.f);
  // q * conj(q) = |q|^2
  const auto q = random_unit(1u);
  const auto one = k::quat_multiply(q, k::quat_conjugate(q));
  CHECK(one.w == Approx(1.f));
  CHECK(std::abs(one.x) + std::abs(one.y) + std::abs(one.z) < 1e-6f);
}

TEST_CASE("quat_normalize gives a unit quaternion") {
  const auto q = k::quat_normalize({2.f, -1.f, 0.5f, 3.f});
  CHECK(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z == Approx(1.f));
  CHECK(q.w == Approx(2.f / std::sqrt(14.25f)));
}

TEST_CASE("quat_to_rotation agrees with Eigen and composes like the product") {
  for (std::uint32_t s = 0; s < 10; ++s) {
    const auto q = random_unit(10u + s);
    float R[9];
    k::quat_to_rotation(R, q);
    const Eigen::Matrix3f E = Eigen::Quaternionf(q.w, q.x, q.y, q.z).toRotationMatrix();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) CHECK(R[3 * r + c] == Approx(E(r, c)).margin(1e-6));
    // R(a * b) = R(a) R(b)
    const auto b = random_unit(50u + s);
    float Rb[9], Rab[9];
    k::quat_to_rotation(Rb, b);
    k::quat_to_rotation(Rab, k::quat_multiply(q, b));
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        float acc = 0.f;
        for (int x = 0; x < 3; ++x) acc += R[3 * r + x] * Rb[3 * x + c];
        CHECK(Rab[3 * r + c] == Approx(acc).margin(1e-5));
      }
  }
}

TEST_CASE("transform_points uses the written element order and reads strided input") {
  const float M[9] = {0.1f, 0.2f, 0.3f, -1.f, 0.f, 2.f, 0.5f, 0.25f, -0.125f};
  const float t[3] = {1.f, -2.f, 0.5f};
  const std::vector<float> in = {1.f, 2.f, 3.f, 99.f, -4.f, 0.5f, 8.f, 99.f};  // x y z intensity
  std::vector<float> out(6);
  k::transform_points(out.data(), in.data(), 4, 2, M, t);
  for (int i = 0; i < 2; ++i) {
    const float x = in[4 * i], y = in[4 * i + 1], z = in[4 * i + 2];
    for (int r = 0; r < 3; ++r) {
      volatile float a = M[3 * r] * x;  // volatile: no contraction in the expectation either
      volatile float b = M[3 * r + 1] * y;
      volatile float ab = a + b;
      volatile float c = M[3 * r + 2] * z;
      volatile float abc = ab + c;
      CHECK(out[3 * i + r] == abc + t[r]);
    }
  }
}

TEST_CASE("warp_points in place equals R x + t") {
  const auto pose = random_pose(3u);
  auto pts = k::test::random_points(100, 4u);
  const auto orig = pts;
  k::warp_points(pts.data(), pts.data(), 100, pose);
  const Eigen::Matrix3f R =
      Eigen::Quaternionf(pose.q.w, pose.q.x, pose.q.y, pose.q.z).toRotationMatrix();
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector3f expected =
        R * Eigen::Vector3f(orig[3 * i], orig[3 * i + 1], orig[3 * i + 2]) +
        Eigen::Vector3f(pose.t[0], pose.t[1], pose.t[2]);
    for (int c = 0; c < 3; ++c) CHECK(pts[3 * i + c] == Approx(expected[c]).margin(1e-4));
  }
}

TEST_CASE("compose_pose equals warping by the current pose, then by the residual") {
  for (std::uint32_t s = 0; s < 5; ++s) {
    const auto residual = random_pose(20u + s), current = random_pose(40u + s);
    const auto composed = k::compose_pose(residual, current);
    CHECK(composed.q.w * composed.q.w + composed.q.x * composed.q.x + composed.q.y * composed.q.y +
              composed.q.z * composed.q.z ==
          Approx(1.f));
    const auto pts = k::test::random_points(20, 60u + s);
    std::vector<float> twice(pts.size()), once(pts.size());
    k::warp_points(twice.data(), pts.data(), 20, current);
    k::warp_points(twice.data(), twice.data(), 20, residual);
    k::warp_points(once.data(), pts.data(), 20, composed);
    for (std::size_t i = 0; i < pts.size(); ++i) CHECK(once[i] == Approx(twice[i]).margin(1e-4));
  }
  // Identity residual leaves the pose unchanged.
  const auto current = random_pose(7u);
  const auto same = k::compose_pose(k::Pose{}, current);
  CHECK(same.t[0] == current.t[0]);
  CHECK(same.q.w == Approx(current.q.w));
}

TEST_CASE("scale_motion: the rotation's angle and the translation times the ratio") {
  auto near = [](float a, double b) { return std::abs(static_cast<double>(a) - b) < 1e-6; };
  for (std::uint32_t seed = 1; seed <= 20; ++seed) {
    k::Pose p = random_pose(seed);
    // A frame's motion: a turn of up to ~23 deg (w >= 0.98), about a random axis.
    const auto v = k::test::random_values(3, seed + 7, 0.2f);
    p.q = k::quat_normalize({1.f, v[0], v[1], v[2]});
    INFO("seed " << seed);
    const Eigen::Quaterniond q(p.q.w, p.q.x, p.q.y, p.q.z);
    // Ratio 2 and 3 are the rotation applied twice and three times.
    for (const int n : {2, 3}) {
      const k::Pose s = k::scale_motion(p, n);
      Eigen::Quaterniond want = q;
      for (int i = 1; i < n; ++i) want = want * q;
      if (want.w() < 0) want.coeffs() = -want.coeffs();
      CHECK(near(s.q.w, want.w()));
      CHECK(near(s.q.x, want.x()));
      CHECK(near(s.q.y, want.y()));
      CHECK(near(s.q.z, want.z()));
      for (int c = 0; c < 3; ++c)
        CHECK(s.t[c] == static_cast<float>(n * static_cast<double>(p.t[c])));
    }
    // Ratio 1/2 is the square root (the slerp halfway from the identity).
    const k::Pose h = k::scale_motion(p, 0.5);
    const Eigen::Quaterniond half = Eigen::Quaterniond::Identity().slerp(0.5, q);
    CHECK(near(h.q.w, half.w()));
    CHECK(near(h.q.x, half.x()));
    CHECK(near(h.q.y, half.y()));
    CHECK(near(h.q.z, half.z()));
    // -q is the same rotation: the same result.
    k::Pose neg = p;
    neg.q = {-p.q.w, -p.q.x, -p.q.y, -p.q.z};
    const k::Pose a = k::scale_motion(p, 2.5), b = k::scale_motion(neg, 2.5);
    CHECK((a.q.w == b.q.w && a.q.x == b.q.x && a.q.y == b.q.y && a.q.z == b.q.z));
    CHECK(a.q.w >= 0.f);
  }
  // The identity stays the identity at any ratio.
  const k::Pose id = k::scale_motion(k::Pose{}, 4.0);
  CHECK((id.q.w == 1.f && id.q.x == 0.f && id.q.y == 0.f && id.q.z == 0.f));
}

namespace {
bool same(const k::Pose& a, const k::Pose& b) {
  return a.q.w == b.q.w && a.q.x == b.q.x && a.q.y == b.q.y && a.q.z == b.q.z && a.t[0] == b.t[0] &&
         a.t[1] == b.t[1] && a.t[2] == b.t[2];
}
}  // namespace

TEST_CASE("mirror_pose is M T M, and warping commutes with the mirror bit for bit") {
  const Eigen::Matrix3d M = Eigen::Vector3d(-1, 1, 1).asDiagonal();
  for (std::uint32_t seed = 1; seed <= 20; ++seed) {
    INFO("seed " << seed);
    const k::Pose p = random_pose(seed);
    const k::Pose m = k::mirror_pose(p);
    float R[9], Rm[9];
    k::quat_to_rotation(R, p.q);
    k::quat_to_rotation(Rm, m.q);
    Eigen::Matrix3d want;
    for (int i = 0; i < 9; ++i) want(i / 3, i % 3) = R[i];
    want = M * want * M;
    for (int i = 0; i < 9; ++i) CHECK(static_cast<double>(Rm[i]) == want(i / 3, i % 3));
    CHECK((m.t[0] == -p.t[0] && m.t[1] == p.t[1] && m.t[2] == p.t[2]));
    CHECK(same(k::mirror_pose(m), p));  // its own inverse

    // warp(mirror(x); mirror(pose)) == mirror(warp(x; pose)): the network's warps of a mirrored
    // frame are the mirrored warps, without rounding.
    const auto pts = k::test::random_values(3 * 50, seed + 200, 20.f);
    std::vector<float> mirrored(pts.size()), warped(pts.size()), warped_mirrored(pts.size());
    k::mirror_points(mirrored.data(), pts.data(), 50);
    k::warp_points(warped.data(), pts.data(), 50, p);
    k::warp_points(warped_mirrored.data(), mirrored.data(), 50, m);
    k::mirror_points(warped.data(), warped.data(), 50);  // in place
    for (std::size_t i = 0; i < pts.size(); ++i) CHECK(warped_mirrored[i] == warped[i]);
  }
}

TEST_CASE(
    "pose_midpoint is the slerp at 1/2 and the mean translation, symmetric and mirror-exact") {
  for (std::uint32_t seed = 1; seed <= 20; ++seed) {
    INFO("seed " << seed);
    k::Pose a = random_pose(seed);
    // b: a turned by up to ~20 deg more, so the pair is as close as two estimates of a frame.
    const auto v = k::test::random_values(3, seed + 300, 0.17f);
    k::Pose b = random_pose(seed + 1000);
    b.q = k::quat_normalize(k::quat_multiply(k::quat_normalize({1.f, v[0], v[1], v[2]}), a.q));
    const k::Pose mid = k::pose_midpoint(a, b);
    Eigen::Quaterniond qa(a.q.w, a.q.x, a.q.y, a.q.z), qb(b.q.w, b.q.x, b.q.y, b.q.z);
    Eigen::Quaterniond want = qa.slerp(0.5, qb);
    if (want.w() < 0) want.coeffs() = -want.coeffs();
    CHECK(std::abs(static_cast<double>(mid.q.w) - want.w()) < 1e-6);
    CHECK(std::abs(static_cast<double>(mid.q.x) - want.x()) < 1e-6);
    CHECK(std::abs(static_cast<double>(mid.q.y) - want.y()) < 1e-6);
    CHECK(std::abs(static_cast<double>(mid.q.z) - want.z()) < 1e-6);
    CHECK(mid.q.w >= 0.f);
    for (int c = 0; c < 3; ++c)
      CHECK(mid.t[c] ==
            static_cast<float>((static_cast<double>(a.t[c]) + static_cast<double>(b.t[c])) / 2));
    CHECK(same(k::pose_midpoint(b, a), mid));
    // -q_b is the same rotation: the same midpoint.
    k::Pose neg = b;
    neg.q = {-b.q.w, -b.q.x, -b.q.y, -b.q.z};
    CHECK(same(k::pose_midpoint(a, neg), mid));
    CHECK(same(k::pose_midpoint(neg, a), mid));
    // The stream averages a view with the mirror of the mirrored view: swapping the views
    // (mirrored input) must give the mirrored average exactly.
    CHECK(same(k::pose_midpoint(k::mirror_pose(b), k::mirror_pose(a)), k::mirror_pose(mid)));
    const k::Pose self = k::pose_midpoint(a, a);  // a pose's average with itself is itself
    const float sign = a.q.w < 0 ? -1.f : 1.f;
    CHECK(std::abs(self.q.w - sign * a.q.w) < 1e-6f);
    CHECK(std::abs(self.q.x - sign * a.q.x) < 1e-6f);
    CHECK(std::abs(self.q.y - sign * a.q.y) < 1e-6f);
    CHECK(std::abs(self.q.z - sign * a.q.z) < 1e-6f);
    for (int c = 0; c < 3; ++c) CHECK(self.t[c] == a.t[c]);
  }
}
