// dslo_bench's FLOP count (bench/frame_gemms.hpp) against a count written here from the sizes
// of docs/layer_graph.md alone, the structure of its product list against the network's layer
// table, the scaling of a config by N, and the GEMM timer running (no timing is asserted).
#include <array>
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include "dslo/error.hpp"
#include "frame_gemms.hpp"
#include "gemm_rate.hpp"
#include "network/layer_graph.hpp"

using dslo::bench::frame_gemms;
using dslo::bench::FrameKind;
using dslo::bench::Gemm;
using dslo::bench::sum_flops;

namespace {

// The sizes the default ModelConfig does not already have (refine k 6 / 4, upconv_k 8,
// relay_k 4, coarse k_self 4 are the same in both configs below).
dslo::ModelConfig config(int num_points, const std::array<dslo::LevelConfig, 4>& levels,
                         int coarse_k_query, int coarse_sa_k) {
  dslo::ModelConfig c;
  c.num_points = num_points;
  c.levels = levels;
  c.coarse_k_query = coarse_k_query;
  c.coarse_k_self = 4;
  c.refine_k_query = 6;
  c.refine_k_self = 4;
  c.coarse_sa_k = coarse_sa_k;
  c.upconv_k = 8;
  c.relay_k = 4;
  return c;
}
// docs/layer_graph.md "Model config" (the paper's sizes), and tests/data/golden_small_weights.
dslo::ModelConfig full_config() {
  return config(8192, {{{2048, 32}, {1024, 32}, {256, 16}, {64, 16}}}, 32, 16);
}
dslo::ModelConfig small_config() {
  return config(1024, {{{256, 16}, {128, 16}, {64, 8}, {32, 8}}}, 16, 8);
}

// The naive count: every product written out by hand from the layer widths of
// docs/layer_graph.md, the first layers split as kernels/layers/ describes in its headers.
double mm(double rows, double in, double out) { return 2.0 * rows * in * out; }

struct Naive {
  double pyramid = 0, coarse = 0, level3 = 0, level2 = 0, level1 = 0, level0 = 0;
  [[nodiscard]] double total() const {
    return pyramid + coarse + level3 + level2 + level1 + level0;
  }
};

Naive naive_flops(const dslo::ModelConfig& c, bool reuse, bool coarse, bool relay) {
  const double C[4] = {16, 32, 64, 128};
  double n[4], k[4];
  for (int l = 0; l < 4; ++l) {
    n[l] = c.levels[static_cast<std::size_t>(l)].points;
    k[l] = c.levels[static_cast<std::size_t>(l)].k;
  }
  // Attentive cost volume: embed [128, 64, 64] over [G (10), f (C), g (C)], query_geo [64] over
  // G, query_attn [128, 64] over 128, self_geo [64] over G, self_attn [128, 64] over
  // [self_geo (64), f (C), e (64)]; split: f, g, e per point, G and self_geo per pair.
  auto cv = [](double pts, double ch, double kq, double ks) {
    const double pq = pts * kq, ps = pts * ks;
    return mm(pts, ch, 128) + mm(pts, ch, 128) + mm(pq, 10, 128)  // embed.0: f, g, G
           + mm(pq, 128, 64) + mm(pq, 64, 64)                     // embed.1, embed.2
           + mm(pq, 10, 64)                                       // query_geo
           + mm(pq, 128, 128) + mm(pq, 128, 64)                   // query_attn
           + mm(pts, ch, 128) + mm(pts, 64, 128)                  // self_attn.0: f, e
           + mm(ps, 10, 64)                                       // self_geo
           + mm(ps, 64, 128) + mm(ps, 128, 64);                   // self_attn.0 geo, .1
  };
  // Set upconv: pair [128, 64] over [h (64), dx (3)] (h per coarse point), point [64].
  auto upconv = [](double fine, double coarse_pts, double ch, double kk) {
    return mm(coarse_pts, 64, 128) + mm(fine * kk, 3, 128) + mm(fine * kk, 128, 64) +
           mm(fine, 64 + ch, 64);
  };
  const double head = mm(1, 64, 256) + mm(1, 256, 4) + mm(1, 256, 3);

  Naive f;
  double pyramid = mm(n[0] * k[0], 6, 8) + mm(n[0] * k[0], 8, 8) + mm(n[0] * k[0], 8, 16);
  for (int l = 1; l < 4; ++l) {
    const double rows = n[l] * k[l], p = C[l - 1];
    pyramid += mm(rows, 3 + p, p) + mm(rows, p, p) + mm(rows, p, C[l]);
  }
  f.pyramid = reuse ? pyramid : 2 * pyramid;
  if (coarse) {
    const double sa = n[3] * c.coarse_sa_k;
    f.coarse = cv(n[2], 64, c.coarse_k_query, c.coarse_k_self) + mm(sa, 67, 128) + mm(sa, 128, 64) +
               mm(sa, 64, 64)                            // coarse.sa
               + mm(n[3], 192, 128) + mm(n[3], 128, 64)  // coarse.mask
               + head;
  }
  f.level3 = cv(n[3], 128, c.refine_k_query, c.refine_k_self) + 3 * mm(n[3], 320, 64) +
             mm(n[3], 256, 64)                         // LSTM gates
             + mm(n[3], 192, 128) + mm(n[3], 128, 64)  // mask.l3
             + head;
  if (relay) {
    const double pairs = n[3] * c.relay_k;
    f.level3 += 2 * (mm(pairs, 67, 64) + mm(pairs, 64, 64));
  }
  double* level[3] = {&f.level0, &f.level1, &f.level2};
  for (int l = 2; l >= 0; --l) {
    *level[l] = cv(n[l], C[l], c.refine_k_query, c.refine_k_self) +
                2 * upconv(n[l], n[l + 1], C[l], c.upconv_k) +
                3 * mm(n[l], 128 + C[l], 64)                             // GRU gates
                + mm(n[l], 128 + C[l], 128) + mm(n[l], 128, 64) + head;  // mask.l, head.l
  }
  return f;
}

void check_against_naive(const dslo::ModelConfig& c, const dslo::OdometryOptions& o, FrameKind kind,
                         bool reuse, bool coarse, bool relay) {
  const auto f = sum_flops(frame_gemms(c, o, kind));
  const Naive naive = naive_flops(c, reuse, coarse, relay);
  CHECK(f.pyramid == naive.pyramid);
  CHECK(f.coarse == naive.coarse);
  CHECK(f.level3 == naive.level3);
  CHECK(f.level2 == naive.level2);
  CHECK(f.level1 == naive.level1);
  CHECK(f.level0 == naive.level0);
  CHECK(f.total() == naive.total());
}

}  // namespace

TEST_CASE("bench: executed FLOPs of a frame equal the count by hand", "[tools][bench][flops]") {
  for (const auto& c : {full_config(), small_config()}) {
    CAPTURE(c.num_points);
    dslo::OdometryOptions full, no_seq, no_reuse, no_temporal, nearest;
    // The paper's relay on (the library's default is off): every schedule but no_temporal.
    full.temporal = no_seq.temporal = no_reuse.temporal = nearest.temporal = true;
    no_seq.sequential_init = false;
    no_reuse.reuse_pyramid = false;
    no_reuse.sequential_init = false;
    no_temporal.temporal = false;
    nearest.relay = dslo::RelayMode::kNearest;
    check_against_naive(c, full, FrameKind::kSteady, true, false, true);
    check_against_naive(c, no_seq, FrameKind::kSteady, true, true, true);
    check_against_naive(c, no_reuse, FrameKind::kSteady, false, true, true);
    check_against_naive(c, no_temporal, FrameKind::kSteady, true, false, false);
    check_against_naive(c, nearest, FrameKind::kSteady, true, false, false);
    check_against_naive(c, full, FrameKind::kFirstPair, true, true, false);
    const auto first = sum_flops(frame_gemms(c, full, FrameKind::kFirstFrame));
    CHECK(first.total() == first.pyramid);
    CHECK(first.pyramid == naive_flops(c, true, false, false).pyramid);
  }
  // The full config, full schedule, steady state: 3 770 726 400 FLOPs executed (the figure
  // dslo_bench prints as 3.771 GFLOP), 5 065 717 760 nominal
  // (computed separately in Python from the same widths).
  // With the library's default (the relay off) the relay's 8 585 216 are not executed.
  const auto c = full_config();
  dslo::OdometryOptions paper;
  paper.temporal = true;
  CHECK(sum_flops(frame_gemms(c, paper, FrameKind::kSteady)).total() == 3770726400.0);
  CHECK(sum_flops(frame_gemms(c, paper, FrameKind::kSteady, false)).total() == 5065717760.0);
  CHECK(sum_flops(frame_gemms(c, {}, FrameKind::kSteady)).total() == 3770726400.0 - 8585216.0);
}

TEST_CASE("bench: FLOPs of single layers and parts, by hand", "[tools][bench][flops]") {
  // The pyramid of the full config: rows x (sum of in x out) x 2, rows = centroids x k:
  //   l0: 2048*32 x (6*8 + 8*8 + 8*16 = 240)         x 2 = 31 457 280
  //   l1: 1024*32 x (19*16 + 16*16 + 16*32 = 1072)   x 2 = 70 254 592
  //   l2:  256*16 x (35*32 + 32*32 + 32*64 = 4192)   x 2 = 34 340 864
  //   l3:   64*16 x (67*64 + 64*64 + 64*128 = 16576) x 2 = 33 947 648   sum 170 000 384
  const auto c = full_config();
  dslo::OdometryOptions full, no_reuse, no_temporal, nearest;
  full.temporal = no_reuse.temporal = nearest.temporal = true;  // the paper's relay on
  no_reuse.reuse_pyramid = false;
  no_temporal.temporal = false;
  nearest.relay = dslo::RelayMode::kNearest;
  const auto first = sum_flops(frame_gemms(c, full, FrameKind::kFirstFrame));
  CHECK(first.pyramid == 170000384.0);
  CHECK(first.total() == first.pyramid);  // a first frame only builds its pyramid
  CHECK(sum_flops(frame_gemms(c, no_reuse, FrameKind::kSteady)).pyramid == 2 * 170000384.0);

  // The learned relay: 2 paths x 64*4 pairs x (67*64 + 64*64 = 8384) x 2 = 8 585 216 FLOPs, on
  // steady-state frames only.
  const auto steady = sum_flops(frame_gemms(c, full, FrameKind::kSteady));
  const auto first_pair = sum_flops(frame_gemms(c, full, FrameKind::kFirstPair));
  CHECK(steady.coarse == 0);     // sequential initialisation skips the coarse estimate
  CHECK(first_pair.coarse > 0);  // the first pair runs it
  CHECK(steady.level3 - first_pair.level3 == 8585216.0);
  CHECK(sum_flops(frame_gemms(c, no_temporal, FrameKind::kSteady)).level3 == first_pair.level3);
  CHECK(sum_flops(frame_gemms(c, nearest, FrameKind::kSteady)).level3 == first_pair.level3);

  // Level 0 with one point in every set and every k = 1 (so split and unsplit agree), C_0 = 16:
  //   cv.l0:   embed 42*128 + 128*64 + 64*64 = 17664; query_geo 10*64 = 640; query_attn
  //            128*128 + 128*64 = 24576; self_geo 640; self_attn 144*128 + 128*64 = 26624 -> 70144
  //   up.l0:   2 x (pair 67*128 + 128*64 = 16768, point 80*64 = 5120)                  -> 43776
  //   gru.l0:  3 x 144*64                                                              -> 27648
  //   mask.l0: [E_0 (64), F_0 (16), CM (64)]: 144*128 + 128*64                          -> 26624
  //   head.l0: 64*256 + 256*4 + 256*3                                                  -> 18176
  //   total 186368 multiply-adds = 372 736 FLOPs. (tools/common/flops.cpp, removed, counted
  //   mask.l{2,1,0} over 192 + C inputs: 208*128 here, 8192 multiply-adds too many.)
  dslo::ModelConfig one;
  one.num_points = 1;
  one.levels = {{{1, 1}, {1, 1}, {1, 1}, {1, 1}}};
  one.coarse_k_query = one.coarse_k_self = one.refine_k_query = one.refine_k_self = 1;
  one.coarse_sa_k = one.upconv_k = one.relay_k = 1;
  CHECK(sum_flops(frame_gemms(one, {}, FrameKind::kSteady)).level0 == 372736.0);
  CHECK(sum_flops(frame_gemms(one, {}, FrameKind::kSteady, false)).level0 == 372736.0);
}

TEST_CASE("bench: the products cover every layer of the layer table, split parts tile it",
          "[tools][bench][flops]") {
  const auto c = full_config();
  dslo::OdometryOptions no_seq;  // coarse estimate and learned relay: every layer runs
  no_seq.sequential_init = false;
  no_seq.temporal = true;
  const std::vector<Gemm> gemms = frame_gemms(c, no_seq, FrameKind::kSteady);
  std::map<std::string, std::pair<int, int>> shape;  // layer -> (out, in) as the table says
  for (const auto& spec : dslo::network::layer_specs(c)) shape[spec.name] = {spec.out, spec.in};
  std::map<std::string, std::vector<const Gemm*>> by_layer;
  for (const Gemm& g : gemms) {
    REQUIRE(shape.count(g.layer) == 1);
    CHECK(g.out == shape[g.layer].first);
    CHECK(g.layer_in == shape[g.layer].second);
    by_layer[g.layer].push_back(&g);
  }
  CHECK(by_layer.size() == shape.size());  // no layer of the table left out
  for (const auto& [layer, products] : by_layer) {
    CAPTURE(layer);
    // The whole layer once per use, or its columns split into parts that tile [0, in).
    std::set<std::pair<int, int>> parts;
    bool split = false;
    for (const Gemm* g : products) {
      CHECK(g->col0 >= 0);
      CHECK(g->col0 + g->in <= g->layer_in);
      if (!g->part.empty()) {
        split = true;
        parts.insert({g->col0, g->in});
      } else {
        CHECK(g->col0 == 0);
        CHECK(g->in == g->layer_in);
      }
    }
    if (!split) continue;
    int next = 0;
    for (const auto& [col0, in] : parts) {
      CHECK(col0 == next);
      next = col0 + in;
    }
    CHECK(next == shape[layer].second);
  }
  // The split layers are the three of the layer headers, at every level.
  std::set<std::string> split_layers;
  for (const Gemm& g : gemms)
    if (!g.part.empty()) split_layers.insert(g.layer);
  CHECK(split_layers.count("cv.l0.embed.0") == 1);
  CHECK(split_layers.count("cv.coarse.self_attn.0") == 1);
  CHECK(split_layers.count("up.l2.mask.pair.0") == 1);
  CHECK(split_layers.size() == 5 * 2 + 3 * 2);  // 5 cost volumes x 2, 3 levels x 2 upconvs
}

TEST_CASE("bench: a config scaled by N keeps its ks, or says which rule it breaks",
          "[tools][bench]") {
  const auto c = full_config();
  const auto s = dslo::bench::scaled_config(c, 2048);
  CHECK(s.num_points == 2048);
  CHECK(s.levels[0].points == 512);
  CHECK(s.levels[1].points == 256);
  CHECK(s.levels[2].points == 64);
  CHECK(s.levels[3].points == 16);
  CHECK(s.levels[0].k == 32);
  CHECK(s.coarse_k_query == 32);
  CHECK(dslo::bench::scaled_config(c, 16384).levels[0].points == 4096);
  // The products scale with N: every row count is proportional to the level sizes, except the
  // four pose heads' single rows.
  const double heads = 4 * 2.0 * (64 * 256 + 256 * 4 + 256 * 3);
  const double f8192 = sum_flops(frame_gemms(c, {}, FrameKind::kSteady)).total();
  const double f2048 = sum_flops(frame_gemms(s, {}, FrameKind::kSteady)).total();
  CHECK(f2048 - heads == (f8192 - heads) / 4);
  CHECK_THROWS_WITH(dslo::bench::scaled_config(c, 512),
                    Catch::Contains("N = 512") && Catch::Contains("levels 128/64/16/4") &&
                        Catch::Contains("coarse_cv.k_query = 32 must be in [1, 16]"));
  CHECK_THROWS_WITH(dslo::bench::scaled_config(c, 65536),
                    Catch::Contains("num_points = 65536 must be in [1, 32768]"));
  CHECK_NOTHROW(frame_gemms(dslo::bench::scaled_config(c, 8192), {}, FrameKind::kSteady));
}

TEST_CASE("bench: the GEMM timer runs every shape of a frame once", "[tools][bench]") {
  const auto c = small_config();
  const std::vector<Gemm> gemms = frame_gemms(c, {}, FrameKind::kSteady);
  std::set<std::vector<long long>> distinct;
  for (const Gemm& g : gemms)
    distinct.insert({g.rows, g.in, g.out, g.block_rows, g.layer_in, g.parallel, g.accumulate});
  for (const int threads : {1, 2}) {
    dslo::bench::GemmTimer timer(threads, 0, 1);
    const double ms = timer.frame_ms(gemms);
    CHECK(std::isfinite(ms));
    CHECK(ms >= 0);
    CHECK(timer.shapes() == distinct.size());
    CHECK(timer.frame_ms(gemms) == ms);  // cached: the same shapes are not timed again
    CHECK(timer.shapes() == distinct.size());
  }
}
