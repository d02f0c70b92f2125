#pragma once
// De-skewing a spinning sensor's scan: every point moved into the sensor frame of the reference
// instant, assuming constant velocity over the revolution. KITTI's scans carry no per-point time,
// so a point's time is derived from its azimuth: a revolution sweeps the full circle once,
// starting and ending half a turn from the reference azimuth, where s = 0.
//
// s (in revolutions, [-0.5, 0.5)): for a clockwise spin (z up; Velodynes), s = -(a - a_ref) / 2pi
// with the azimuth a = atan2(y, x) wrapped to (a_ref - pi, a_ref + pi]; counter-clockwise the sign
// flips. The sensor at time s, in the reference sensor frame, is exp(s xi) with xi = log(M) and M
// the sensor's motion over one revolution (the later frame in the earlier), so a point p measured
// at time s lies at exp(s xi) p in the reference frame.
#include <array>

#include <Eigen/Geometry>

namespace dslo::refine {

/// atan2 within 2e-5 rad (a polynomial: the de-skew's time needs no more).
float fast_atan2(float y, float x);

/// A point's time within the revolution [revolutions], in [-0.5, 0.5).
float scan_time(float x, float y, bool clockwise, float reference_azimuth);

class Deskewer {
 public:
  /// Time steps of the motion table: a point's time is rounded to the nearest of kSteps steps
  /// (a revolution / 1024: at 30 m/s, 1.5 mm).
  static constexpr int kSteps = 1024;

  /// M: the sensor's motion over one revolution (see the file comment).
  void set_motion(const Eigen::Isometry3d& M, bool clockwise, double reference_azimuth);
  /// xyz (n, 3) in place.
  void apply(float* xyz, int n) const;

 private:
  struct Step {
    float r[9], t[3];
  };
  std::array<Step, kSteps> table_{};
  bool clockwise_ = true;
  float reference_ = 0.f;
};

}  // namespace dslo::refine
