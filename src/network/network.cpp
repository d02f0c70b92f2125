#include "network/network.hpp"

#include <algorithm>
#include <chrono>

#include "kernels/fps.hpp"
#include "kernels/layers/blocks.hpp"
#include "kernels/layers/set_abstraction.hpp"
#include "network/layer_graph.hpp"

namespace dslo::network {
namespace {

using layers::sz;
constexpr int kW = 64;  // width of every embedding, mask and cost volume

double elapsed_ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

void tap_floats(const Tap* tap, const std::string& name, const float* v, int rows, int cols) {
  if (tap != nullptr && *tap) (*tap)(name, v, nullptr, rows, cols);
}
void tap_indices(const Tap* tap, const std::string& name, const std::int32_t* v, int rows, int cols) {
  if (tap != nullptr && *tap) (*tap)(name, nullptr, v, rows, cols);
}
bool tapping(const Tap* tap) { return tap != nullptr && static_cast<bool>(*tap); }
void tap_pose(const Tap* tap, const std::string& name, const kernels::Pose& pose) {
  if (!tapping(tap)) return;
  const float q[4] = {pose.q.w, pose.q.x, pose.q.y, pose.q.z};
  (*tap)("pose." + name + ".q", q, nullptr, 1, 4);
  (*tap)("pose." + name + ".t", pose.t, nullptr, 1, 3);
}

// out (rows, sum of widths) = [a (rows, wa), b (rows, wb), c (rows, wc)] (c optional).
void concat(float* out, int rows, const float* a, int wa, const float* b, int wb, const float* c = nullptr, int wc = 0) {
  const int w = wa + wb + wc;
  for (int r = 0; r < rows; ++r) {
    float* row = out + sz(r) * sz(w);
    std::copy(a + sz(r) * sz(wa), a + sz(r + 1) * sz(wa), row);
    std::copy(b + sz(r) * sz(wb), b + sz(r + 1) * sz(wb), row + wa);
    if (c != nullptr) std::copy(c + sz(r) * sz(wc), c + sz(r + 1) * sz(wc), row + wa + wb);
  }
}

void gather_xyz(float* out, const float* xyz, const std::int32_t* idx, int count) {
  for (int i = 0; i < count; ++i) std::copy(xyz + 3 * sz(idx[i]), xyz + 3 * sz(idx[i] + 1), out + 3 * sz(i));
}

// The level's mask MLP over a concatenation built in ws.mask_in.
void mask_mlp(float* out, const float* in, int in_width, int rows, const layers::Mlp& m, Workspace& ws) {
  layers::mlp_parallel(out, kW, in, in_width, rows, m, layers::Activation::kRelu, ws.arena.data(), ws.num_threads);
}

// CV(S_l warped, R_l; k_q, k_s): the k_q nearest reference points of each warped source point,
// then the attentive cost volume into ws.cv_out. `level` selects the sets; `name` the trace key.
void cost_volume_level(const std::string& name, const layers::CostVolumeWeights& w, const FramePyramid& S,
                       const FramePyramid& R, int level, const float* p_warped, int k_query, const std::int32_t* self_nbr,
                       int k_self, Workspace& ws, const Tap* tap) {
  const auto l = static_cast<std::size_t>(level);
  const int n = S.n[l], m = R.n[l];
  R.knn(level).search(ws.nbr_query.data(), p_warped, n, k_query, ws.num_threads);
  layers::cost_volume(ws.cv_out.data(), tapping(tap) ? ws.cv_embedding.data() : nullptr, p_warped, S.feat[l].data(), n,
                      R.xyz[l].data(), R.feat[l].data(), m, ws.nbr_query.data(), k_query, self_nbr, k_self, w,
                      ws.arena.data(), ws.num_threads);
  if (tapping(tap)) {
    tap_floats(tap, "cv." + name, ws.cv_out.data(), n, kW);
    tap_indices(tap, "cv." + name + ".query_idx", ws.nbr_query.data(), n, k_query);
    tap_indices(tap, "cv." + name + ".self_idx", self_nbr, n, k_self);
    tap_floats(tap, "cv." + name + ".embedding", ws.cv_embedding.data(), n, kW);
  }
}

// network.md "Pose head": the residual (q_d, t_d) of one level.
kernels::Pose head_residual(const float* embedding, const float* mask, int n, const layers::PoseHeadWeights& head) {
  float q[4], t[3];
  layers::pose_head(q, t, embedding, mask, n, head);
  kernels::Pose residual;
  residual.q = {q[0], q[1], q[2], q[3]};
  std::copy(t, t + 3, residual.t);
  return residual;
}

}  // namespace

void Workspace::allocate(const ModelConfig& c, int threads) {
  num_threads = threads;
  const int n0 = c.levels[0].points, n2 = c.levels[2].points, n3 = c.levels[3].points;
  std::size_t max_query = sz(n2) * sz(c.coarse_k_query), max_x = 0, max_mask_in = sz(n3) * 192;
  std::size_t arena_floats = kernels::fps_workspace_floats(c.num_points);
  for (int l = 0; l < 4; ++l) {
    const int nl = c.levels[static_cast<std::size_t>(l)].points, cl = feature_width(l);
    max_query = std::max(max_query, sz(nl) * sz(c.refine_k_query));
    max_x = std::max(max_x, sz(nl) * sz(kW + cl));
    max_mask_in = std::max(max_mask_in, sz(nl) * sz(192 + cl));
    // Pyramid set abstraction of level l.
    layers::Mlp probe;  // widths only matter: [C, C, 2C] (level 0: [8, 8, 16]) over 3 + C_{l-1}
    const int cin = l == 0 ? 3 : feature_width(l - 1);
    const int w0 = l == 0 ? 8 : cin, w2 = l == 0 ? 16 : 2 * cin;
    probe.depth = 3;
    probe.layer[0] = {nullptr, nullptr, w0, 3 + cin, 0};
    probe.layer[1] = {nullptr, nullptr, w0, w0, 0};
    probe.layer[2] = {nullptr, nullptr, w2, w0, 0};
    arena_floats = std::max(arena_floats, layers::set_abstraction_workspace_floats(probe, c.levels[static_cast<std::size_t>(l)].k, threads));
    arena_floats = std::max(arena_floats, layers::cost_volume_workspace_floats(nl, nl, c.refine_k_query, c.refine_k_self, threads));
    if (l < 3) {
      const int n_coarse = c.levels[static_cast<std::size_t>(l + 1)].points;
      arena_floats = std::max(arena_floats, layers::set_upconv_workspace_floats(n_coarse, c.upconv_k, cl, threads));
      arena_floats = std::max(arena_floats, layers::gru_workspace_floats(nl, kW + cl));
    }
  }
  // Coarse estimate: CV2 at level 2, set abstraction [128, 64, 64] over 67 inputs, masks [128, 64].
  arena_floats = std::max(arena_floats, layers::cost_volume_workspace_floats(n2, n2, c.coarse_k_query, c.coarse_k_self, threads));
  layers::Mlp sa;
  sa.depth = 3;
  sa.layer[0] = {nullptr, nullptr, 128, 67, 0};
  sa.layer[1] = {nullptr, nullptr, 64, 128, 0};
  sa.layer[2] = {nullptr, nullptr, 64, 64, 0};
  arena_floats = std::max(arena_floats, layers::set_abstraction_workspace_floats(sa, c.coarse_sa_k, threads));
  layers::Mlp mask_probe;
  mask_probe.depth = 2;
  mask_probe.layer[0] = {nullptr, nullptr, 128, 192, 0};
  mask_probe.layer[1] = {nullptr, nullptr, 64, 128, 0};
  arena_floats = std::max(arena_floats, layers::mlp_parallel_scratch_floats(mask_probe, threads));
  arena_floats = std::max(arena_floats, layers::lstm_workspace_floats(n3, 192));
  arena_floats = std::max(arena_floats, layers::relay_workspace_floats(n3, c.relay_k));

  nbr_query.assign(max_query, 0);
  relay_nbr.assign(sz(n3) * sz(c.relay_k), 0);
  warped.assign(sz(n0) * 3, 0.f);
  cv_out.assign(sz(n0) * kW, 0.f);
  cv_embedding.assign(sz(n0) * kW, 0.f);
  coarse_embedding.assign(sz(n3) * kW, 0.f);
  coarse_mask.assign(sz(n3) * kW, 0.f);
  x.assign(max_x, 0.f);
  relay_cell.assign(sz(n3) * kW, 0.f);
  relay_hidden.assign(sz(n3) * kW, 0.f);
  for (std::size_t l = 0; l < 4; ++l) {
    embedding[l].assign(sz(c.levels[l].points) * kW, 0.f);
    mask[l].assign(sz(c.levels[l].points) * kW, 0.f);
  }
  up_embedding.assign(sz(n0) * kW, 0.f);
  up_mask.assign(sz(n0) * kW, 0.f);
  mask_in.assign(max_mask_in, 0.f);
  arena.assign(arena_floats, 0.f);
}

void build_pyramid(FramePyramid& f, const NetworkWeights& weights, const ModelConfig& config, bool source_neighbourhoods,
                   Workspace& ws, const Tap* tap) {
  const int nt = ws.num_threads;
  f.grid[0].set_points(f.points.data(), f.num_points);
  // network.md "Point feature pyramid": FPS centroids of the level below, grouping, MLP, max.
  for (int l = 0; l < 4; ++l) {
    const auto L = static_cast<std::size_t>(l);
    const LevelConfig& level = config.levels[L];
    const float* xyz_in = l == 0 ? f.points.data() : f.xyz[L - 1].data();
    const int n_in = l == 0 ? f.num_points : f.n[L - 1];
    const float* feat_in = l == 0 ? xyz_in : f.feat[L - 1].data();  // level 0 groups [x_j - x_c, x_j]
    const int c_in = l == 0 ? 3 : feature_width(l - 1);
    // FPS synchronises its threads once per pick: below ~4k points a pick costs less than a
    // barrier, so the small levels run on the calling thread (same picks for any thread count).
    kernels::fps(f.fps_idx[L].data(), xyz_in, n_in, f.n[L], ws.arena.data(), n_in >= 4096 ? nt : 1);
    gather_xyz(f.xyz[L].data(), xyz_in, f.fps_idx[L].data(), f.n[L]);
    if (level.grouping == Grouping::kKnn) {
      f.knn(l - 1).search(f.groups[L].data(), f.xyz[L].data(), f.n[L], level.k, nt);
    } else {
      f.ball[L].set_points(xyz_in, n_in, false);  // brute-force ball query (reserved: no allocation)
      f.ball[L].ball_query(f.groups[L].data(), f.xyz[L].data(), f.n[L], level.radius, level.k, nt);
    }
    layers::set_abstraction(f.feat[L].data(), f.xyz[L].data(), f.n[L], xyz_in, feat_in, c_in, f.groups[L].data(), level.k,
                            weights.pyramid[L], ws.arena.data(), nt);
    f.grid[L + 1].set_points(f.xyz[L].data(), f.n[L]);
    if (tapping(tap)) {
      const std::string name = "pyramid.l" + std::to_string(l);
      tap_floats(tap, name + ".xyz", f.xyz[L].data(), f.n[L], 3);
      tap_floats(tap, name + ".features", f.feat[L].data(), f.n[L], feature_width(l));
      tap_indices(tap, name + ".fps_idx", f.fps_idx[L].data(), 1, f.n[L]);
      tap_indices(tap, name + ".group_idx", f.groups[L].data(), f.n[L], level.k);
    }
  }
  f.has_source_neighbourhoods = source_neighbourhoods;
  if (source_neighbourhoods) {
    // Decision 5: CV step-2 neighbours on the unwarped source; decision 6: upconv neighbours.
    for (int l = 0; l < 4; ++l) {
      const auto L = static_cast<std::size_t>(l);
      f.knn(l).search(f.self_nbr[L].data(), f.xyz[L].data(), f.n[L], config.refine_k_self, nt);
      if (l < 3) f.knn(l + 1).search(f.up_nbr[L].data(), f.xyz[L].data(), f.n[L], config.upconv_k, nt);
    }
    if (config.coarse_k_self == config.refine_k_self)
      f.coarse_self_nbr = f.self_nbr[2];
    else
      f.knn(2).search(f.coarse_self_nbr.data(), f.xyz[2].data(), f.n[2], config.coarse_k_self, nt);
    // Decision 12: level 3's own groups when they are the same kNN search.
    if (config.levels[3].grouping == Grouping::kKnn && config.levels[3].k == config.coarse_sa_k)
      f.coarse_sa_groups = f.groups[3];
    else
      f.knn(2).search(f.coarse_sa_groups.data(), f.xyz[3].data(), f.n[3], config.coarse_sa_k, nt);
  }
  f.valid = true;
}

kernels::Pose run_pair(const FramePyramid& S, const FramePyramid& R, const kernels::Pose* init,
                       const PairState* state_in, RelayMode relay, const NetworkWeights& w, const ModelConfig& config,
                       PairState& state_out, Workspace& ws, PairTimings& timings, const Tap* tap) {
  const int nt = ws.num_threads;
  const int n3 = S.n[3];
  kernels::Pose pose;  // the pose that warps the current level's source; identity to start
  auto clock = std::chrono::steady_clock::now();

  // network.md "Initial pose": the coarse estimate, or (q0, t0) from sequential initialisation.
  if (init == nullptr) {
    // CV2 = CV(S_2 unwarped, R_2; coarse k_q, k_s).
    cost_volume_level("coarse", w.cv_coarse, S, R, 2, S.xyz[2].data(), config.coarse_k_query,
                      S.coarse_self_nbr.data(), config.coarse_k_self, ws, tap);
    // E_c: set abstraction from level 2 onto the level-3 centroids over [x_j - x_c, CV2_j].
    layers::set_abstraction(ws.coarse_embedding.data(), S.xyz[3].data(), n3, S.xyz[2].data(), ws.cv_out.data(), kW,
                            S.coarse_sa_groups.data(), config.coarse_sa_k, w.coarse_sa, ws.arena.data(), nt);
    // M_c = MLP[128, 64]([F_3, E_c]); the coarse head's residual composes over identity.
    concat(ws.mask_in.data(), n3, S.feat[3].data(), 128, ws.coarse_embedding.data(), kW);
    mask_mlp(ws.coarse_mask.data(), ws.mask_in.data(), 192, n3, w.coarse_mask, ws);
    pose = kernels::compose_pose(head_residual(ws.coarse_embedding.data(), ws.coarse_mask.data(), n3, w.head_coarse),
                                 kernels::Pose{});
    if (tapping(tap)) {
      tap_floats(tap, "coarse.embedding", ws.coarse_embedding.data(), n3, kW);
      tap_floats(tap, "coarse.mask", ws.coarse_mask.data(), n3, kW);
      tap_indices(tap, "coarse.sa_idx", S.coarse_sa_groups.data(), n3, config.coarse_sa_k);
      tap_pose(tap, "coarse", pose);
    }
  } else {
    pose = *init;
  }
  timings.coarse = init == nullptr ? elapsed_ms(clock) : 0.0;
  clock = std::chrono::steady_clock::now();

  // Level 3: warp S_3 by (q0, t0); RE3 = CV(warped S_3, R_3; 6, 4); x = [RE3, F_3].
  kernels::warp_points(ws.warped.data(), S.xyz[3].data(), n3, pose);
  cost_volume_level("l3", w.cv[3], S, R, 3, ws.warped.data(), config.refine_k_query, S.self_nbr[3].data(),
                    config.refine_k_self, ws, tap);
  concat(ws.x.data(), n3, ws.cv_out.data(), kW, S.feat[3].data(), 128);
  // Motion information relay: the previous pair's (c, E) on R_3, gathered by each warped p_i.
  if (state_in != nullptr && state_in->valid) {
    R.knn(3).search(ws.relay_nbr.data(), ws.warped.data(), n3, config.relay_k, nt);
    if (relay == RelayMode::kNearest) {
      layers::relay_nearest(ws.relay_cell.data(), n3, state_in->cell.data(), ws.relay_nbr.data(), config.relay_k);
      layers::relay_nearest(ws.relay_hidden.data(), n3, state_in->hidden.data(), ws.relay_nbr.data(), config.relay_k);
    } else {
      layers::relay_learned(ws.relay_cell.data(), ws.warped.data(), n3, R.xyz[3].data(), state_in->cell.data(),
                            ws.relay_nbr.data(), config.relay_k, w.relay_cell, ws.arena.data());
      layers::relay_learned(ws.relay_hidden.data(), ws.warped.data(), n3, R.xyz[3].data(), state_in->hidden.data(),
                            ws.relay_nbr.data(), config.relay_k, w.relay_hidden, ws.arena.data());
    }
    tap_indices(tap, "relay.idx", ws.relay_nbr.data(), n3, config.relay_k);
  } else {
    // First pair of a sequence (or temporal off): c' = E' = 0.
    std::fill(ws.relay_cell.begin(), ws.relay_cell.end(), 0.f);
    std::fill(ws.relay_hidden.begin(), ws.relay_hidden.end(), 0.f);
  }
  // Peephole LSTM -> (c, E3); M3 = MLP[128, 64]([E3, F_3]); head l3 over (q0, t0).
  layers::lstm(state_out.cell.data(), ws.embedding[3].data(), ws.relay_cell.data(), ws.relay_hidden.data(), ws.x.data(),
               192, n3, w.lstm, ws.arena.data(), nt);
  std::copy(ws.embedding[3].begin(), ws.embedding[3].end(), state_out.hidden.begin());
  state_out.valid = true;
  concat(ws.mask_in.data(), n3, ws.embedding[3].data(), kW, S.feat[3].data(), 128);
  mask_mlp(ws.mask[3].data(), ws.mask_in.data(), 192, n3, w.mask[3], ws);
  {
    pose = kernels::compose_pose(head_residual(ws.embedding[3].data(), ws.mask[3].data(), n3, w.head[3]), pose);
  }
  if (tapping(tap)) {
    tap_floats(tap, "warped.l3", ws.warped.data(), n3, 3);
    tap_floats(tap, "relay.cell", ws.relay_cell.data(), n3, kW);
    tap_floats(tap, "relay.hidden", ws.relay_hidden.data(), n3, kW);
    tap_floats(tap, "lstm.cell", state_out.cell.data(), n3, kW);
    tap_floats(tap, "lstm.hidden", ws.embedding[3].data(), n3, kW);
    tap_floats(tap, "mask.l3", ws.mask[3].data(), n3, kW);
    tap_pose(tap, "l3", pose);
  }
  timings.level3 = elapsed_ms(clock);

  // Levels 2, 1, 0: gated hierarchical refinement (network.md "Levels 2, 1, 0").
  for (int l = 2; l >= 0; --l) {
    clock = std::chrono::steady_clock::now();
    const auto L = static_cast<std::size_t>(l);
    const std::string name = "l" + std::to_string(l);
    const int n = S.n[L], cl = feature_width(l);
    // Warp S_l by the pose of level l+1; RE = CV(warped S_l, R_l; 6, 4).
    kernels::warp_points(ws.warped.data(), S.xyz[L].data(), n, pose);
    cost_volume_level(name, w.cv[L], S, R, l, ws.warped.data(), config.refine_k_query, S.self_nbr[L].data(),
                      config.refine_k_self, ws, tap);
    // CE = Up_E(E_{l+1}), CM = Up_M(M_{l+1}) over one shared (unwarped) neighbour search.
    layers::set_upconv(ws.up_embedding.data(), S.xyz[L].data(), S.feat[L].data(), cl, n, S.xyz[L + 1].data(),
                       ws.embedding[L + 1].data(), S.n[L + 1], S.up_nbr[L].data(), config.upconv_k, w.up_embedding[L],
                       ws.arena.data(), nt);
    layers::set_upconv(ws.up_mask.data(), S.xyz[L].data(), S.feat[L].data(), cl, n, S.xyz[L + 1].data(),
                       ws.mask[L + 1].data(), S.n[L + 1], S.up_nbr[L].data(), config.upconv_k, w.up_mask[L],
                       ws.arena.data(), nt);
    // GRU over x = [RE, F_l]: E_l. Mask M_l = MLP[128, 64]([E_l, F_l, CM]). Head over pose l+1.
    concat(ws.x.data(), n, ws.cv_out.data(), kW, S.feat[L].data(), cl);
    layers::gru(ws.embedding[L].data(), ws.up_embedding.data(), ws.x.data(), kW + cl, n, w.gru[L], ws.arena.data(), nt);
    concat(ws.mask_in.data(), n, ws.embedding[L].data(), kW, S.feat[L].data(), cl, ws.up_mask.data(), kW);
    mask_mlp(ws.mask[L].data(), ws.mask_in.data(), 128 + cl, n, w.mask[L], ws);
    pose = kernels::compose_pose(head_residual(ws.embedding[L].data(), ws.mask[L].data(), n, w.head[L]), pose);
    if (tapping(tap)) {
      tap_floats(tap, "warped." + name, ws.warped.data(), n, 3);
      tap_indices(tap, "up." + name + ".idx", S.up_nbr[L].data(), n, config.upconv_k);
      tap_floats(tap, "up." + name + ".embedding", ws.up_embedding.data(), n, kW);
      tap_floats(tap, "up." + name + ".mask", ws.up_mask.data(), n, kW);
      tap_floats(tap, "gru." + name, ws.embedding[L].data(), n, kW);
      tap_floats(tap, "mask." + name, ws.mask[L].data(), n, kW);
      tap_pose(tap, name, pose);
    }
    (l == 2 ? timings.level2 : l == 1 ? timings.level1 : timings.level0) = elapsed_ms(clock);
  }
  return pose;
}

}  // namespace dslo::network
