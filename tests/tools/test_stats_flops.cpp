// Latency statistics, progress formatting and the analytic FLOP count.
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "common/flops.hpp"
#include "common/progress.hpp"
#include "common/stats.hpp"

using namespace dslo::tools;

namespace {
dslo::ModelConfig default_config() {  // layer_graph.md, "Model config"
  dslo::ModelConfig c;
  c.levels = {{{2048, 32}, {1024, 32}, {256, 16}, {64, 16}}};
  return c;
}
}  // namespace

TEST_CASE("quantiles interpolate like numpy", "[tools][stats]") {
  const std::vector<double> v = {5, 1, 4, 2, 3};  // sorted: 1 2 3 4 5
  CHECK(quantile(v, 0.5) == Approx(3));
  CHECK(quantile(v, 0.9) == Approx(4.6));  // position 0.9 * 4 = 3.6
  CHECK(quantile(v, 0.0) == Approx(1));
  CHECK(quantile(v, 1.0) == Approx(5));
  CHECK(quantile({}, 0.5) == 0);
  const auto s = latency_stats(v);
  CHECK(s.count == 5);
  CHECK(s.mean == Approx(3));
  CHECK(s.p95 == Approx(4.8));
  CHECK(s.max == 5);
}

TEST_CASE("progress lines carry frame, rate, ETA and latency", "[tools][progress]") {
  CHECK(format_duration(59.6) == "1:00");
  CHECK(format_duration(3725) == "1:02:05");
  CHECK(format_duration(-1) == "--:--");
  const std::string bar = format_progress(25, 100, 5.0, 81.25, 10);
  CHECK(bar == "[##........] 25/100  5.0 frames/s  ETA 0:15  last 81.2 ms");
  CHECK(format_progress(100, 100, 5.0, 80.0, 0) == "100/100  5.0 frames/s  ETA 0:00  last 80.0 ms");
}

TEST_CASE("FLOPs of the pyramid, by hand", "[tools][flops]") {
  // rows x (sum of in x out) x 2, rows = centroids x k:
  //   l0: 2048*32 x (6*8 + 8*8 + 8*16 = 240)        x 2 = 31 457 280
  //   l1: 1024*32 x (19*16 + 16*16 + 16*32 = 1072)  x 2 = 70 254 592
  //   l2:  256*16 x (35*32 + 32*32 + 32*64 = 4192)  x 2 = 34 340 864
  //   l3:   64*16 x (67*64 + 64*64 + 64*128 = 16576) x 2 = 33 947 648   sum 170 000 384
  const auto c = default_config();
  dslo::OdometryOptions full;
  const FrameFlops first = frame_flops(c, full, FrameKind::kFirstFrame);
  CHECK(first.pyramid == 170000384.0);
  CHECK(first.total() == first.pyramid);  // a first frame only builds its pyramid

  dslo::OdometryOptions no_reuse;
  no_reuse.reuse_pyramid = false;
  CHECK(frame_flops(c, no_reuse, FrameKind::kSteady).pyramid == 2 * 170000384.0);
}

TEST_CASE("FLOPs of a refinement level, by hand", "[tools][flops]") {
  // One level-0 point, every neighbour count 1, C_0 = 16:
  //   cv.l0:  embed 42*128 + 128*64 + 64*64 = 17664; query_geo 10*64 = 640;
  //           query_attn 128*128 + 128*64 = 24576; self_geo 640; self_attn 144*128 + 128*64
  //           = 26624                                                       -> 70144
  //   up.l0:  2 x (pair 67*128 + 128*64 = 16768, point 80*64 = 5120)        -> 43776
  //   gru.l0: 3 x 144*64                                                    -> 27648
  //   mask.l0: 208*128 + 128*64                                             -> 34816
  //   head.l0: 64*256 + 256*4 + 256*3                                       -> 18176
  //   total 194560 multiply-adds = 389120 FLOPs
  auto c = default_config();
  c.levels[0] = {1, 1};
  c.refine_k_query = c.refine_k_self = 1;
  c.upconv_k = 1;
  CHECK(frame_flops(c, {}, FrameKind::kSteady).level0 == 389120.0);
}

TEST_CASE("the schedule decides which parts are counted", "[tools][flops]") {
  const auto c = default_config();
  dslo::OdometryOptions full, no_seq, no_temporal, nearest;
  no_seq.sequential_init = false;
  no_temporal.temporal = false;
  nearest.relay = dslo::RelayMode::kNearest;
  const FrameFlops steady = frame_flops(c, full, FrameKind::kSteady);
  const FrameFlops first_pair = frame_flops(c, full, FrameKind::kFirstPair);
  CHECK(steady.coarse == 0);     // sequential initialisation skips it
  CHECK(first_pair.coarse > 0);  // the first pair runs it
  CHECK(frame_flops(c, no_seq, FrameKind::kSteady).coarse == first_pair.coarse);
  // The learned relay: 2 paths x 64*4 pairs x (67*64 + 64*64 = 8384) x 2 = 8 585 216 FLOPs,
  // on steady-state frames only.
  CHECK(steady.level3 - first_pair.level3 == 8585216.0);
  CHECK(frame_flops(c, no_temporal, FrameKind::kSteady).level3 == first_pair.level3);
  CHECK(frame_flops(c, nearest, FrameKind::kSteady).level3 == first_pair.level3);
  CHECK(steady.level0 > steady.level1);  // the largest level dominates
}
