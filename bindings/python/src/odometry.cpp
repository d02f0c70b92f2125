// Bindings of the public API (include/dslo/): Model, OdometryOptions and RefineOptions, Odometry,
// FrameResult with its RefineReport and StageTimings, and their enums. Thin: every behaviour is
// the library's; what is added here is the numpy conversion, the GIL release and a per-stream
// lock (one Python stream pushed from two threads waits instead of racing).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>

#include <cstddef>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "bindings.hpp"
#include "dslo/dslo.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace dslo::python {
namespace {

using Matrix4 = nb::ndarray<nb::numpy, double, nb::shape<4, 4>>;
using MatrixIn = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;
using ScanArray = nb::ndarray<const float, nb::ndim<2>, nb::device::cpu>;

/// A 4x4 homogeneous matrix (a new numpy array) from a rigid transform.
Matrix4 to_numpy(const Isometry3& T) {
  auto* data = new double[16];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) data[4 * r + c] = T.linear()(r, c);
    data[4 * r + 3] = T.translation()(r);
  }
  data[12] = data[13] = data[14] = 0.0;
  data[15] = 1.0;
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  return Matrix4(data, {4, 4}, owner);
}

/// A rigid transform from a 4x4 (bottom row 0 0 0 1) or 3x4 matrix; the library checks the rest.
Isometry3 from_numpy(const MatrixIn& a, const char* name) {
  const std::size_t rows = a.shape(0), cols = a.shape(1);
  if ((rows != 3 && rows != 4) || cols != 4)
    value_error(std::string(name) + ": expected a 4x4 or 3x4 matrix, got " + std::to_string(rows) +
                "x" + std::to_string(cols));
  if (rows == 4 && !(a(3, 0) == 0.0 && a(3, 1) == 0.0 && a(3, 2) == 0.0 && a(3, 3) == 1.0))
    value_error(std::string(name) + ": the bottom row must be 0 0 0 1");
  Isometry3 T = Isometry3::Identity();
  for (std::size_t r = 0; r < 3; ++r) {
    for (std::size_t c = 0; c < 3; ++c)
      T.linear()(static_cast<int>(r), static_cast<int>(c)) = a(r, c);
    T.translation()(static_cast<int>(r)) = a(r, 3);
  }
  return T;
}

/// A scan as push() reads it. Zero copy when the array is float32 on the CPU, 2-D, at least 3
/// columns, with contiguous rows (column stride 1, row stride >= 3: a C-contiguous (N, C) array,
/// or a column slice such as a[:, :3] of one); anything else is copied once into a C-contiguous
/// float32 array (numpy.ascontiguousarray) and `copied` says so.
struct Scan {
  ScanArray array;  // holds the buffer for the duration of push()
  const float* data = nullptr;
  std::size_t count = 0, stride = 3;
  bool copied = false;
};

bool readable_in_place(const ScanArray& a) {
  if (a.shape(1) < 3 || a.stride(1) != 1) return false;
  return a.shape(0) <= 1 || a.stride(0) >= 3;
}

Scan as_scan(nb::handle points) {
  Scan s;
  if (!nb::try_cast(points, s.array, /*convert=*/false) || !readable_in_place(s.array)) {
    nb::module_ np = nb::module_::import_("numpy");
    nb::object copy = np.attr("ascontiguousarray")(points, "dtype"_a = np.attr("float32"));
    if (!nb::try_cast(copy, s.array, false) || s.array.shape(1) < 3) {
      const std::string shape = nb::cast<std::string>(nb::repr(np.attr("shape")(copy)));
      value_error(
          "points: expected an (N, 3) or (N, 4) array (N rows of C >= 3 floats: x, y, "
          "z[, intensity, ...]), got shape " +
          shape);
    }
    s.copied = true;
  }
  s.count = s.array.shape(0);
  s.data = s.count ? s.array.data() : nullptr;
  s.stride = s.count > 1 ? static_cast<std::size_t>(s.array.stride(0)) : s.array.shape(1);
  return s;
}

/// One stream and the lock that serialises pushes from several Python threads.
struct Stream {
  Stream(std::shared_ptr<const Model> m, const Isometry3& T, const OdometryOptions& o)
      : model(m), odometry(std::move(m), T, o) {}
  std::shared_ptr<const Model> model;
  Odometry odometry;
  std::mutex mutex;
};

/// What push() returns: the library's FrameResult, and whether the input was copied.
struct Frame : FrameResult {
  bool input_copied = false;
};

/// Keyword construction for the option structs: T(**kwargs) sets each named field.
template <typename T>
void init_from_kwargs(T* self, const nb::kwargs& kwargs) {
  nb::object tmp = nb::cast(T{});
  for (auto [key, value] : kwargs) {
    const std::string name = nb::cast<std::string>(key);
    if (name.empty() || name[0] == '_' || !nb::hasattr(tmp, key))
      type_error(nb::cast<std::string>(tmp.type().attr("__name__")) + ": no option named '" + name +
                 "'");
    nb::setattr(tmp, key, value);
  }
  new (self) T(nb::cast<const T&>(tmp));
}

void bind_enums(nb::module_& m) {
  nb::enum_<FrameStatus>(m, "FrameStatus", "Why a frame got (or did not get) a pose")
      .value("ok", FrameStatus::kOk)
      .value("first_frame", FrameStatus::kFirstFrame)
      .value("empty_frame", FrameStatus::kEmptyFrame)
      .value("invalid_input", FrameStatus::kInvalidInput)
      .value("too_few_points", FrameStatus::kTooFewPoints)
      .value("degenerate", FrameStatus::kDegenerate)
      .value("non_finite", FrameStatus::kNonFinite)
      .value("implausible_motion", FrameStatus::kImplausibleMotion)
      .value("refine_fallback", FrameStatus::kRefineFallback);
  nb::enum_<InitSource>(m, "InitSource", "Where level 3's initial pose came from")
      .value("none", InitSource::kNone)
      .value("coarse", InitSource::kCoarse)
      .value("sequential", InitSource::kSequential)
      .value("sequential_scaled", InitSource::kSequentialScaled);
  nb::enum_<RelayMode>(m, "RelayMode")
      .value("learned", RelayMode::kLearned)
      .value("nearest", RelayMode::kNearest);
  nb::enum_<Grouping>(m, "Grouping").value("knn", Grouping::kKnn).value("ball", Grouping::kBall);
  nb::enum_<RefinePrior>(m, "RefinePrior", "Where the refinement's motion prior comes from")
      .value("network", RefinePrior::kNetwork)
      .value("constant_velocity", RefinePrior::kConstantVelocity);
  nb::enum_<RefineStatus>(m, "RefineStatus", "What the refinement did with one frame")
      .value("off", RefineStatus::kOff)
      .value("applied", RefineStatus::kApplied)
      .value("map_started", RefineStatus::kMapStarted)
      .value("map_restarted", RefineStatus::kMapRestarted)
      .value("too_few_points", RefineStatus::kTooFewPoints)
      .value("too_few_matches", RefineStatus::kTooFewMatches)
      .value("degenerate", RefineStatus::kDegenerate)
      .value("not_converged", RefineStatus::kNotConverged)
      .value("large_correction", RefineStatus::kLargeCorrection)
      .value("few_inliers", RefineStatus::kFewInliers)
      .value("non_finite", RefineStatus::kNonFinite);
}

void bind_model(nb::module_& m) {
  nb::class_<LevelConfig>(m, "LevelConfig")
      .def_ro("points", &LevelConfig::points)
      .def_ro("k", &LevelConfig::k)
      .def_ro("grouping", &LevelConfig::grouping)
      .def_ro("radius", &LevelConfig::radius);
  nb::class_<ModelConfig>(m, "ModelConfig", "The model config read from the weights file")
      .def_ro("num_points", &ModelConfig::num_points)
      .def_ro("sample_seed", &ModelConfig::sample_seed)
      .def_ro("ground_y_max", &ModelConfig::ground_y_max)
      .def_ro("crop_abs_x", &ModelConfig::crop_abs_x)
      .def_ro("crop_abs_z", &ModelConfig::crop_abs_z)
      .def_ro("levels", &ModelConfig::levels)
      .def_ro("coarse_k_query", &ModelConfig::coarse_k_query)
      .def_ro("coarse_k_self", &ModelConfig::coarse_k_self)
      .def_ro("refine_k_query", &ModelConfig::refine_k_query)
      .def_ro("refine_k_self", &ModelConfig::refine_k_self)
      .def_ro("coarse_sa_k", &ModelConfig::coarse_sa_k)
      .def_ro("upconv_k", &ModelConfig::upconv_k)
      .def_ro("relay_k", &ModelConfig::relay_k);
  nb::class_<Model>(m, "Model",
                    "A loaded, validated, immutable DSLO network; share one between streams")
      .def_static(
          "load",
          [](const std::string& path) {
            nb::gil_scoped_release release;
            return Model::load(path);
          },
          "path"_a,
          "Reads and validates a weights file; dslo.Error names the file and the first problem")
      .def_prop_ro("config", &Model::config, nb::rv_policy::reference_internal)
      .def_prop_ro("description", &Model::description)
      .def_prop_ro("path", &Model::path)
      .def("__repr__", [](const Model& model) {
        return "dslo.Model('" + model.path() +
               "', num_points=" + std::to_string(model.config().num_points) + ")";
      });
}

void bind_options(nb::module_& m) {
  nb::class_<RefineOptions>(m, "RefineOptions",
                            "The scan-to-map refinement's settings (include/dslo/refine.hpp)")
      .def("__init__", &init_from_kwargs<RefineOptions>, "Defaults, then each keyword's field")
      .def_rw("enabled", &RefineOptions::enabled)
      .def_rw("prior", &RefineOptions::prior)
      .def_rw("seed_network", &RefineOptions::seed_network)
      .def_rw("min_range", &RefineOptions::min_range)
      .def_rw("max_range", &RefineOptions::max_range)
      .def_rw("scan_voxel", &RefineOptions::scan_voxel)
      .def_rw("source_voxel", &RefineOptions::source_voxel)
      .def_rw("deskew", &RefineOptions::deskew)
      .def_rw("deskew_auto", &RefineOptions::deskew_auto)
      .def_rw("deskew_trial_frames", &RefineOptions::deskew_trial_frames)
      .def_rw("deskew_trial_motion", &RefineOptions::deskew_trial_motion)
      .def_rw("deskew_trial_max_frames", &RefineOptions::deskew_trial_max_frames)
      .def_rw("scan_period", &RefineOptions::scan_period)
      .def_rw("clockwise", &RefineOptions::clockwise)
      .def_rw("reference_azimuth", &RefineOptions::reference_azimuth)
      .def_rw("map_voxel", &RefineOptions::map_voxel)
      .def_rw("map_radius", &RefineOptions::map_radius)
      .def_rw("map_capacity", &RefineOptions::map_capacity)
      .def_rw("max_points_per_voxel", &RefineOptions::max_points_per_voxel)
      .def_rw("min_points_per_voxel", &RefineOptions::min_points_per_voxel)
      .def_rw("plane_noise", &RefineOptions::plane_noise)
      .def_rw("min_plane_spread", &RefineOptions::min_plane_spread)
      .def_rw("max_plane_thickness", &RefineOptions::max_plane_thickness)
      .def_rw("max_iterations", &RefineOptions::max_iterations)
      .def_rw("rotation_eps", &RefineOptions::rotation_eps)
      .def_rw("translation_eps", &RefineOptions::translation_eps)
      .def_rw("initial_threshold", &RefineOptions::initial_threshold)
      .def_rw("min_threshold", &RefineOptions::min_threshold)
      .def_rw("max_threshold", &RefineOptions::max_threshold)
      .def_rw("reference_range", &RefineOptions::reference_range)
      .def_rw("threshold_window", &RefineOptions::threshold_window)
      .def_rw("min_points", &RefineOptions::min_points)
      .def_rw("min_match_ratio", &RefineOptions::min_match_ratio)
      .def_rw("min_condition", &RefineOptions::min_condition)
      .def_rw("max_correction", &RefineOptions::max_correction)
      .def_rw("max_correction_angle", &RefineOptions::max_correction_angle)
      .def_rw("max_fallbacks", &RefineOptions::max_fallbacks)
      .def_rw("prefer_inliers", &RefineOptions::prefer_inliers)
      .def_rw("min_inlier_ratio", &RefineOptions::min_inlier_ratio)
      .def_rw("min_inlier_history", &RefineOptions::min_inlier_history)
      .def_rw("yaw_search_steps", &RefineOptions::yaw_search_steps)
      .def_rw("yaw_search_step", &RefineOptions::yaw_search_step)
      .def_rw("search_inlier_ratio", &RefineOptions::search_inlier_ratio)
      .def_rw("max_acceleration", &RefineOptions::max_acceleration)
      .def_rw("max_angular_acceleration", &RefineOptions::max_angular_acceleration);
  nb::class_<OdometryOptions>(m, "OdometryOptions",
                              "The stream's run-time settings (include/dslo/config.hpp)")
      .def("__init__", &init_from_kwargs<OdometryOptions>, "Defaults, then each keyword's field")
      .def_rw("reuse_pyramid", &OdometryOptions::reuse_pyramid)
      .def_rw("sequential_init", &OdometryOptions::sequential_init)
      .def_rw("scale_init", &OdometryOptions::scale_init)
      .def_rw("temporal", &OdometryOptions::temporal)
      .def_rw("relay", &OdometryOptions::relay)
      .def_rw("mirror_average", &OdometryOptions::mirror_average)
      .def_rw("num_threads", &OdometryOptions::num_threads)
      .def_rw("max_speed", &OdometryOptions::max_speed)
      .def_rw("max_turn_rate", &OdometryOptions::max_turn_rate)
      .def_rw("frame_interval", &OdometryOptions::frame_interval)
      .def_rw("min_points", &OdometryOptions::min_points)
      .def_rw("min_extent", &OdometryOptions::min_extent)
      .def_rw("max_coordinate", &OdometryOptions::max_coordinate)
      .def_rw("max_rejections", &OdometryOptions::max_rejections)
      .def_rw("refine", &OdometryOptions::refine,
              "RefineOptions, changed in place: opts.refine.enabled = True");
}

void bind_results(nb::module_& m) {
  nb::class_<StageTimings>(m, "StageTimings", "Wall-clock time of each stage of one push() [ms]")
      .def_ro("preprocess", &StageTimings::preprocess)
      .def_ro("pyramid", &StageTimings::pyramid)
      .def_ro("coarse", &StageTimings::coarse)
      .def_ro("level3", &StageTimings::level3)
      .def_ro("level2", &StageTimings::level2)
      .def_ro("level1", &StageTimings::level1)
      .def_ro("level0", &StageTimings::level0)
      .def_ro("refine", &StageTimings::refine)
      .def_ro("total", &StageTimings::total)
      .def("as_dict", [](const StageTimings& t) {
        nb::dict d;
        d["preprocess"] = t.preprocess, d["pyramid"] = t.pyramid, d["coarse"] = t.coarse;
        d["level3"] = t.level3, d["level2"] = t.level2, d["level1"] = t.level1;
        d["level0"] = t.level0, d["refine"] = t.refine, d["total"] = t.total;
        return d;
      });
  nb::class_<RefineReport>(m, "RefineReport", "What the refinement did with one frame")
      .def_ro("status", &RefineReport::status)
      .def_ro("constant_velocity", &RefineReport::constant_velocity)
      .def_ro("scan_points", &RefineReport::scan_points)
      .def_ro("source_points", &RefineReport::source_points)
      .def_ro("matched", &RefineReport::matched)
      .def_ro("inliers", &RefineReport::inliers)
      .def_ro("yaw_searched", &RefineReport::yaw_searched)
      .def_ro("iterations", &RefineReport::iterations)
      .def_ro("condition", &RefineReport::condition)
      .def_ro("threshold", &RefineReport::threshold)
      .def_ro("correction", &RefineReport::correction)
      .def_ro("correction_angle", &RefineReport::correction_angle)
      .def_ro("map_voxels", &RefineReport::map_voxels)
      .def_ro("deskewed", &RefineReport::deskewed)
      .def_prop_ro("is_fallback", [](const RefineReport& r) { return is_fallback(r.status); });
  nb::class_<Frame>(m, "FrameResult", "One push(): the poses, the frame's status, what it took")
      .def_ro("status", &Frame::status)
      .def_prop_ro("ok", &Frame::ok, "True only for a pose that passed every check")
      .def_ro("init", &Frame::init)
      .def_prop_ro(
          "T_world_cur", [](const Frame& f) { return to_numpy(f.T_world_cur); },
          nb::rv_policy::automatic, "4x4: the frame in the first frame after reset (camera 0) [m]")
      .def_prop_ro(
          "T_prev_cur", [](const Frame& f) { return to_numpy(f.T_prev_cur); },
          nb::rv_policy::automatic, "4x4: the frame in the last accepted frame (camera 0) [m]")
      .def_ro("timestamp", &Frame::timestamp)
      .def_ro("points_in", &Frame::points_in)
      .def_ro("points_kept", &Frame::points_kept)
      .def_ro("timings", &Frame::timings)
      .def_ro("refine", &Frame::refine)
      .def_ro("input_copied", &Frame::input_copied,
              "True when push() had to copy the points (not float32, or rows not contiguous)")
      .def("__repr__", [](const Frame& f) {
        const auto& t = f.T_world_cur.translation();
        return std::string("dslo.FrameResult(status=") + to_string(f.status) + ", t=[" +
               std::to_string(t.x()) + ", " + std::to_string(t.y()) + ", " + std::to_string(t.z()) +
               "], refine=" + to_string(f.refine.status) +
               ", total_ms=" + std::to_string(f.timings.total) + ")";
      });
}

void bind_stream(nb::module_& m) {
  nb::class_<Stream>(m, "Odometry", "One stream of scans in, one pose per scan out")
      .def(
          "__init__",
          [](Stream* self, std::shared_ptr<const Model> model,
             const std::optional<MatrixIn>& T_cam_lidar,
             const std::optional<OdometryOptions>& options) {
            const Isometry3 T =
                T_cam_lidar ? from_numpy(*T_cam_lidar, "T_cam_lidar") : Isometry3::Identity();
            new (self) Stream(std::move(model), T, options.value_or(OdometryOptions{}));
          },
          "model"_a, "T_cam_lidar"_a = nb::none(), "options"_a = nb::none(),
          "T_cam_lidar maps sensor points into camera 0 (KITTI Tr; default identity)")
      .def(
          "push",
          [](Stream& self, nb::handle points, double timestamp) {
            const Scan scan = as_scan(points);
            Frame frame;
            {
              nb::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(self.mutex);
              static_cast<FrameResult&>(frame) =
                  self.odometry.push(scan.data, scan.count, scan.stride, timestamp);
            }
            frame.input_copied = scan.copied;
            return frame;
          },
          "points"_a, "timestamp"_a = 0.0,
          "One scan (N, C >= 3) in the sensor frame [m] at `timestamp` [s]; the GIL is released "
          "while it runs. Zero copy for float32 with contiguous rows, else one copy.")
      .def("reset",
           [](Stream& self) {
             nb::gil_scoped_release release;
             std::lock_guard<std::mutex> lock(self.mutex);
             self.odometry.reset();
           })
      .def_prop_ro("options", [](const Stream& self) { return self.odometry.options(); })
      .def_prop_ro("frames_since_reset",
                   [](Stream& self) {
                     nb::gil_scoped_release release;
                     std::lock_guard<std::mutex> lock(self.mutex);
                     return self.odometry.frames_since_reset();
                   })
      .def_prop_ro("model", [](const Stream& self) { return self.model; });
}

}  // namespace

void bind_odometry(nb::module_& m) {
  bind_enums(m);
  bind_model(m);
  bind_options(m);
  bind_results(m);
  bind_stream(m);
}

}  // namespace dslo::python
