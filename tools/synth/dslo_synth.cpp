// dslo_synth OUTDIR --frames N: writes a synthetic KITTI-format sequence.
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "common/cli.hpp"
#include "synth/synth.hpp"

namespace {

constexpr const char* kHelp =
    R"(usage: dslo_synth OUTDIR [--frames N] [--columns C] [--speed V] [--seed S]
                   [--scan-format bin|pcd|ply] [--layout kitti|plain]

Writes a synthetic KITTI-format sequence: a street of building facades, parked cars and poles
seen by a 64-beam spinning LiDAR (+2 to -24.8 deg) driving an S-curve at 10 Hz.
  OUTDIR/velodyne/NNNNNN.bin   float32 x, y, z, intensity (Velodyne frame)
  OUTDIR/calib.txt             KITTI-like Tr (Velodyne -> camera 0)
  OUTDIR/times.txt             timestamps [s]
  OUTDIR/poses.txt             ground truth, camera-0 frame, KITTI 3x4 format
  OUTDIR/poses_tum.txt         the same in TUM format (timestamp tx ty tz qx qy qz qw)
Deterministic: the same options give the same files. --scan-format pcd or ply writes the same
points as binary .pcd (fields x y z intensity) or .ply files, --layout plain writes them into
OUTDIR itself (no velodyne/ folder): the other inputs dslo_run takes.

options:
  --frames N    number of scans (default 20)
  --columns C   azimuth steps a revolution (default 1800)
  --speed V     vehicle speed [m/s] (default 10)
  --seed S      scene layout and noise seed (default 1)
  --scan-format F  bin (default), pcd or ply
  --layout L    kitti (default: OUTDIR/velodyne/) or plain (the scans in OUTDIR)
  -h, --help    this help
)";

int synth_main(int argc, char** argv) {
  using namespace dslo::tools;
  ArgParser parser("dslo_synth", kHelp);
  std::string frames = "20", columns = "1800", speed = "10", seed = "1";
  std::string scan_format = "bin", layout = "kitti";
  parser.option("--frames", &frames);
  parser.option("--columns", &columns);
  parser.option("--speed", &speed);
  parser.option("--seed", &seed);
  parser.option("--scan-format", &scan_format);
  parser.option("--layout", &layout);
  std::vector<std::string> args;
  if (!parser.parse(argc, argv, args, 1, 1)) return 0;
  SynthOptions options;
  options.frames = static_cast<int>(parse_long("--frames", frames, 1, 100000));
  options.columns = static_cast<int>(parse_long("--columns", columns, 8, 100000));
  options.speed_mps = parse_double("--speed", speed, 0, 100);
  options.seed = static_cast<std::uint64_t>(parse_long("--seed", seed, 0, 1L << 40));
  ScanFormat format;
  if (!scan_format_of("scan." + scan_format, format))
    throw UsageError("--scan-format: expected bin, pcd or ply, got '" + scan_format + "'");
  if (layout != "kitti" && layout != "plain")
    throw UsageError("--layout: expected kitti or plain, got '" + layout + "'");
  const auto start = std::chrono::steady_clock::now();
  write_synthetic_sequence(args[0], options, format, layout == "plain");
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("dslo_synth: wrote %d frames to %s in %.2f s\n", options.frames, args[0].c_str(),
              seconds);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return dslo::tools::run_tool("dslo_synth", [&] { return synth_main(argc, argv); });
}
