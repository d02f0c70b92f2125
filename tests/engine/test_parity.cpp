// Parity with the PyTorch reference (python/dslo_ref) on its golden vectors (tests/data,
// written by `python -m dslo_ref.golden`): 4 frames of a synthetic scene through the stream.
//  - small config, default switches: every stage of frames 0-2 (first frame, coarse first pair,
//    sequential pair with relayed state), max-abs 1e-4 (relative above 1), indices exact;
//  - both configs, every switch variant: the poses of every level of frames 1-3, quaternions
//    within 1e-5, translations within 1e-4 m, T_prev_cur / T_world_cur within 1e-4.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>

#include "dslo/model.hpp"
#include "odometry/odometry_impl.hpp"
#include "test_support.hpp"

namespace {

using dslo::test::Tensor;

struct FrameCapture {
  std::map<std::string, std::vector<float>> floats;
  std::map<std::string, std::vector<std::int32_t>> indices;
};

struct StreamRun {
  std::vector<dslo::FrameResult> results;
  std::vector<FrameCapture> captures;
};

struct Golden {
  std::map<std::string, Tensor> scans;
  Eigen::Isometry3d Tr = Eigen::Isometry3d::Identity();
};

Golden load_scans() {
  const std::string path = dslo::test::golden_dir() + "/golden_scans.safetensors";
  INFO("golden scans: " << path << " (python -m dslo_ref.golden tests/data)");
  REQUIRE(dslo::test::file_exists(path));
  Golden g;
  g.scans = dslo::test::read_tensors(path);
  const Tensor& tr = g.scans.at("Tr");
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      g.Tr.matrix()(r, c) = static_cast<double>(tr.f32[static_cast<std::size_t>(4 * r + c)]);
  return g;
}

StreamRun run_stream(const std::shared_ptr<const dslo::Model>& model, const Golden& g,
                     const dslo::OdometryOptions& options, bool capture) {
  dslo::OdometryImpl odom(model, g.Tr, options);
  StreamRun run;
  for (int t = 0;; ++t) {
    const auto it = g.scans.find("f" + std::to_string(t) + ".scan");
    if (it == g.scans.end()) break;
    FrameCapture cap;
    if (capture)
      odom.tap = [&cap](const std::string& name, const float* v, const std::int32_t* idx, int rows,
                        int cols) {
        const auto count = static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
        if (v != nullptr)
          cap.floats[name].assign(v, v + count);
        else
          cap.indices[name].assign(idx, idx + count);
      };
    const Tensor& scan = it->second;
    run.results.push_back(odom.push(scan.f32.data(), static_cast<std::size_t>(scan.shape[0]),
                                    static_cast<std::size_t>(scan.shape[1]), 0.1 * t));
    run.captures.push_back(std::move(cap));
  }
  return run;
}

// Worst error seen per tolerance class, printed at the end of the run (the figures the parity
// claim rests on).
std::map<std::string, double>& worst_errors() {
  static std::map<std::string, double> worst;
  return worst;
}
struct PrintWorst {
  PrintWorst() { (void)worst_errors(); }  // the map is built first, so it is destroyed after this
  ~PrintWorst() {
    for (const auto& [what, err] : worst_errors())
      std::printf("parity: worst %-34s %.3g\n", what.c_str(), err);
  }
} print_worst_at_exit;

// |got - want| <= tol * max(1, |want|) for every element; reports the worst element.
void check_close(const std::string& name, const std::vector<float>& got,
                 const std::vector<float>& want, double tol) {
  INFO(name);
  REQUIRE(got.size() == want.size());
  double worst = 0;
  std::size_t worst_i = 0;
  for (std::size_t i = 0; i < got.size(); ++i) {
    const double err = std::fabs(static_cast<double>(got[i]) - static_cast<double>(want[i])) /
                       std::max(1.0, std::fabs(static_cast<double>(want[i])));
    if (!(err <= worst)) {  // NaN counts as worst
      worst = std::isnan(err) ? std::numeric_limits<double>::infinity() : err;
      worst_i = i;
    }
  }
  INFO("worst element " << worst_i << ": engine " << got[worst_i] << ", reference " << want[worst_i]
                        << ", error " << worst);
  CHECK(worst <= tol);
  const std::string what =
      name.find(".pose.") != std::string::npos
          ? (name.back() == 'q' ? "pose quaternion (tol 1e-5)" : "pose translation [m] (tol 1e-4)")
      : name.find("T_") != std::string::npos ? "T matrices (tol 1e-4)"
                                             : "stage activation (tol 1e-4)";
  worst_errors()[what] = std::max(worst_errors()[what], worst);
}

void check_indices(const std::string& name, const std::vector<std::int32_t>& got,
                   const std::vector<std::int32_t>& want) {
  INFO(name);
  REQUIRE(got.size() == want.size());
  std::size_t mismatches = 0, first = got.size();
  for (std::size_t i = 0; i < got.size(); ++i)
    if (got[i] != want[i]) {
      if (mismatches++ == 0) first = i;
    }
  INFO(mismatches << " of " << got.size() << " differ; first at " << first);
  CHECK(mismatches == 0);
}

// Compares every golden entry "<prefix>f<t>.<name>" of one variant with the engine's run.
// Returns how many entries were compared.
int compare_variant(const std::map<std::string, Tensor>& golden, const std::string& prefix,
                    const StreamRun& run) {
  int compared = 0;
  for (const auto& [key, want] : golden) {
    if (key.rfind(prefix + "f", 0) != 0) continue;
    const std::string rest = key.substr(prefix.size() + 1);
    const std::size_t dot = rest.find('.');
    if (dot == std::string::npos) continue;
    const int t = std::stoi(rest.substr(0, dot));
    const std::string name = rest.substr(dot + 1);
    REQUIRE(static_cast<std::size_t>(t) < run.results.size());
    const dslo::FrameResult& r = run.results[static_cast<std::size_t>(t)];
    const FrameCapture& cap = run.captures[static_cast<std::size_t>(t)];
    INFO("frame " << t << ", " << key);
    ++compared;
    if (name == "points_kept") {
      CHECK(static_cast<std::int64_t>(r.points_kept) == want.i32.at(0));
    } else if (name == "init_coarse") {
      CHECK((r.init == dslo::InitSource::kCoarse) == (want.i32.at(0) == 1));
    } else if (name == "T_prev_cur" || name == "T_world_cur") {
      const Eigen::Matrix4d& T =
          name == "T_prev_cur" ? r.T_prev_cur.matrix() : r.T_world_cur.matrix();
      std::vector<float> got(16);
      for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j)
          got[static_cast<std::size_t>(4 * i + j)] = static_cast<float>(T(i, j));
      check_close(key, got, want.f32, 1e-4);
    } else if (name.rfind("pose.", 0) == 0) {
      // Poses: quaternions within 1e-5, translations within 1e-4 m (absolute).
      const bool quaternion = name.back() == 'q';
      const auto it = cap.floats.find(name);
      if (it == cap.floats.end()) {
        // Variants run without the tap: the level-0 pose is in the result.
        REQUIRE(name.rfind("pose.l0.", 0) == 0);
        continue;
      }
      check_close(key, it->second, want.f32, quaternion ? 1e-5 : 1e-4);
    } else if (want.dtype == "I32") {
      const auto it = cap.indices.find(name);
      REQUIRE(it != cap.indices.end());
      check_indices(key, it->second, want.i32);
    } else {
      const auto it = cap.floats.find(name);
      REQUIRE(it != cap.floats.end());
      check_close(key, it->second, want.f32, 1e-4);
    }
  }
  return compared;
}

std::shared_ptr<const dslo::Model> load_golden_model(const std::string& config) {
  const std::string path = dslo::test::golden_dir() + "/golden_" + config + "_weights.safetensors";
  INFO("golden weights: " << path);
  REQUIRE(dslo::test::file_exists(path));
  return dslo::Model::load(path);
}

std::map<std::string, Tensor> load_golden(const std::string& config) {
  const std::string path = dslo::test::golden_dir() + "/golden_" + config + ".safetensors";
  REQUIRE(dslo::test::file_exists(path));
  return dslo::test::read_tensors(path);
}

dslo::OdometryOptions variant_options(const std::string& variant) {
  dslo::OdometryOptions o;
  o.num_threads = 2;
  o.temporal = true;  // the golden vectors' default: the reference's, the paper's method
  if (variant == "reuse_off") o.reuse_pyramid = false;
  if (variant == "seqinit_off") o.sequential_init = false;
  if (variant == "temporal_off") o.temporal = false;
  if (variant == "relay_nearest") o.relay = dslo::RelayMode::kNearest;
  return o;
}

const char* const kVariants[] = {"default", "reuse_off", "seqinit_off", "temporal_off",
                                 "relay_nearest"};

}  // namespace

TEST_CASE("small config: every stage of frames 0-2 matches the reference", "[parity]") {
  const Golden g = load_scans();
  const auto model = load_golden_model("small");
  const auto golden = load_golden("small");
  const StreamRun run = run_stream(model, g, variant_options("default"), /*capture=*/true);
  REQUIRE(run.results.size() == 4);
  CHECK(run.results[0].status == dslo::FrameStatus::kFirstFrame);
  for (std::size_t t = 1; t < 4; ++t) CHECK(run.results[t].status == dslo::FrameStatus::kOk);
  CHECK(run.results[1].init == dslo::InitSource::kCoarse);
  CHECK(run.results[2].init == dslo::InitSource::kSequential);
  // Every golden entry of the default variant is compared (stages, indices, poses, matrices).
  std::map<std::string, Tensor> defaults;
  for (const auto& [key, value] : golden)
    if (key[0] == 'f') defaults[key] = value;
  const int compared = compare_variant(defaults, "", run);
  CHECK(static_cast<std::size_t>(compared) == defaults.size());
  CHECK(compared > 150);  // 3 frames x ~60 stages, the 4th frame's poses
}

TEST_CASE("both configs: poses of every switch variant match the reference", "[parity]") {
  const Golden g = load_scans();
  for (const std::string config : {"small", "full"}) {
    const auto model = load_golden_model(config);
    const auto golden = load_golden(config);
    for (const std::string variant : kVariants) {
      INFO("config " << config << ", variant " << variant);
      const StreamRun run = run_stream(model, g, variant_options(variant), /*capture=*/true);
      std::map<std::string, Tensor> poses;
      const std::string prefix = variant == "default" ? "" : variant + ".";
      for (const auto& [key, value] : golden) {
        if (key.rfind(prefix + "f", 0) != 0) continue;
        const bool pose_like = key.find(".pose.") != std::string::npos ||
                               key.find("T_prev_cur") != std::string::npos ||
                               key.find("T_world_cur") != std::string::npos ||
                               key.find("init_coarse") != std::string::npos;
        if (pose_like) poses[key] = value;
      }
      CHECK(compare_variant(poses, prefix, run) >= 3 * 11);
    }
  }
}

TEST_CASE("reuse_pyramid off gives identical poses, sequential_init off runs the coarse estimate",
          "[parity]") {
  const Golden g = load_scans();
  const auto model = load_golden_model("small");
  const StreamRun full = run_stream(model, g, variant_options("default"), false);
  const StreamRun no_reuse = run_stream(model, g, variant_options("reuse_off"), false);
  const StreamRun no_seq = run_stream(model, g, variant_options("seqinit_off"), false);
  for (std::size_t t = 1; t < full.results.size(); ++t) {
    CHECK(full.results[t].T_prev_cur.matrix() ==
          no_reuse.results[t].T_prev_cur.matrix());  // bit for bit
    CHECK(no_seq.results[t].init == dslo::InitSource::kCoarse);
  }
}
