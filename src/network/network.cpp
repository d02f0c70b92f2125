#include "network/network.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <stdexcept>

#include "kernels/fps.hpp"
#include "kernels/gather.hpp"
#include "kernels/layers/set_abstraction.hpp"
#include "kernels/parallel.hpp"

namespace dslo::network {
namespace {

using kernels::sz;
using layers::kWidth;
using layers::Neighbours;
using layers::PointSet;

// Wall time of a step [ms].
class Stopwatch {
 public:
  double lap() {
    const auto now = std::chrono::steady_clock::now();
    const double ms = std::chrono::duration<double, std::milli>(now - start_).count();
    start_ = now;
    return ms;
  }

 private:
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

// The one tracing helper: forwards a stage to the tap, when a test set one. `on()` guards the
// building of names, so production (no tap) never touches a string.
class Tracer {
 public:
  explicit Tracer(const Tap* tap) : tap_(tap != nullptr && *tap ? tap : nullptr) {}
  [[nodiscard]] bool on() const { return tap_ != nullptr; }
  void floats(const std::string& name, const float* v, int rows, int cols) const {
    if (on()) (*tap_)(name, v, nullptr, rows, cols);
  }
  void indices(const std::string& name, const std::int32_t* v, int rows, int cols) const {
    if (on()) (*tap_)(name, nullptr, v, rows, cols);
  }
  void pose(const std::string& name, const kernels::Pose& p) const {
    if (!on()) return;
    const float q[4] = {p.q.w, p.q.x, p.q.y, p.q.z};
    (*tap_)("pose." + name + ".q", q, nullptr, 1, 4);
    (*tap_)("pose." + name + ".t", p.t, nullptr, 1, 3);
  }

 private:
  const Tap* tap_;
};

// out (rows, wa + wb [+ wc]) = [a, b, c]: the concatenated input of a point-wise MLP.
void concat(float* out, int rows, const float* a, int wa, const float* b, int wb,
            const float* c = nullptr, int wc = 0) {
  const int w = wa + wb + wc;
  kernels::copy_rows(out, w, a, wa, rows, wa);
  kernels::copy_rows(out + wa, w, b, wb, rows, wb);
  if (c != nullptr) kernels::copy_rows(out + wa + wb, w, c, wc, rows, wc);
}

// docs/network.md "Pose head": the residual (q_d, t_d) of one level from E and M.
kernels::Pose head_residual(const float* embedding, const float* mask, int n,
                            const layers::PoseHeadWeights& head) {
  float q[4], t[3];
  layers::pose_head(q, t, embedding, mask, n, head);
  kernels::Pose residual;
  residual.q = {q[0], q[1], q[2], q[3]};
  std::copy(t, t + 3, residual.t);
  return residual;
}

// Threads. A stage (the pyramid, one refinement level) is one parallel region: its layers'
// steps split their fixed blocks statically over the team, with a barrier only where a step
// reads points other threads wrote (kernels/parallel.hpp). A stage over fewer than
// kMinParallelPoints points runs on the calling thread: at 2 threads level 3 (64 points) was
// slower than at 1 (bench/PROFILE.md, section 1); level 2 (256) in parallel is 0.3-1.1 ms faster
// and the frame ~1 ms (section 13; it was not separable from the noise in section 7).
constexpr int kMinParallelPoints = 256;
int stage_threads(int points, int num_threads) {
  return points >= kMinParallelPoints ? num_threads : 1;
}

// Where a refinement level's region keeps its buffers in Workspace::arena [floats]: the cost
// volume's and the two set upconvs' per-point parts, then one scratch a thread, shared by the
// thread's steps (each uses it inside one block only), a multiple of 16 floats so that every
// thread's scratch has the same alignment.
struct LevelArena {
  std::size_t up_embedding = 0, up_mask = 0, scratch = 0, per_thread = 0, total = 0;
};
LevelArena level_arena(const NetworkWeights& w, const ModelConfig& c, int l, int threads) {
  const auto L = sz(l);
  const int n = c.levels[L].points, n_coarse = c.levels[L + 1].points;
  LevelArena a;
  a.up_embedding = layers::cost_volume_point_floats(w.cv[L], n, n);
  a.up_mask = a.up_embedding + layers::set_upconv_coarse_floats(w.up_embedding[L], n_coarse);
  a.scratch = a.up_mask + layers::set_upconv_coarse_floats(w.up_mask[L], n_coarse);
  a.per_thread =
      std::max({layers::cost_volume_thread_floats(w.cv[L], c.refine_k_query, c.refine_k_self),
                layers::set_upconv_thread_floats(w.up_embedding[L], c.upconv_k),
                layers::set_upconv_thread_floats(w.up_mask[L], c.upconv_k),
                layers::gru_workspace_floats(kernels::kRowBlock, kWidth + feature_width(l)),
                kernels::mlp_scratch_floats(w.mask[L], kernels::kRowBlock)});
  a.per_thread = (a.per_thread + 15) / 16 * 16;
  a.total = a.scratch + sz(threads) * a.per_thread;
  return a;
}

// Where the pyramid's region keeps level 0's set abstraction in Workspace::arena [floats]: after
// the FPS's workspace, since level 0 runs beside the FPS chain (levels 1-3 run after it and use
// the arena from its start). A multiple of 16 floats, as every thread's part is.
std::size_t pyramid_level0_offset(const ModelConfig& c) {
  return (kernels::fps_workspace_floats(c.num_points) + 15) / 16 * 16;
}

// One pair's forward, step by step (docs/network.md "Level 3" and "Levels 2, 1, 0").
class PairForward {
 public:
  // `threads`: the team size of the stages' regions (at most ws.num_threads; 1 where the pair
  // runs on one thread of an enclosing region, beside other work).
  PairForward(const FramePyramid& S, const FramePyramid& R, const NetworkWeights& w,
              const ModelConfig& config, Workspace& ws, const Tracer& trace, int threads)
      : S_(S), R_(R), w_(w), config_(config), ws_(ws), trace_(trace), threads_(threads) {}

  // "Initial pose": CV2 on the unwarped level 2, a set abstraction onto level 3 (E_c), its mask
  // M_c over [F_3, E_c], and the coarse head's residual over the identity.
  kernels::Pose coarse_estimate() {
    const int n3 = S_.n[3];
    cost_volume("coarse", w_.cv_coarse, 2, S_.xyz[2].data(),
                {S_.coarse_self_nbr.data(), config_.coarse_k_self}, config_.coarse_k_query);
    const Neighbours groups{S_.coarse_sa_groups.data(), config_.coarse_sa_k};
    layers::set_abstraction(ws_.coarse_embedding.data(), S_.xyz[3].data(), n3,
                            PointSet{S_.xyz[2].data(), ws_.cv_out.data(), S_.n[2], kWidth}, groups,
                            w_.coarse_sa, ws_.arena.data(), stage_threads(n3, threads_));
    concat(ws_.mask_in.data(), n3, S_.feat[3].data(), feature_width(3), ws_.coarse_embedding.data(),
           kWidth);
    mask_mlp(ws_.coarse_mask.data(), feature_width(3) + kWidth, n3, w_.coarse_mask);
    const kernels::Pose pose = kernels::compose_pose(
        head_residual(ws_.coarse_embedding.data(), ws_.coarse_mask.data(), n3, w_.head_coarse),
        kernels::Pose{});
    if (trace_.on()) {
      trace_.floats("coarse.embedding", ws_.coarse_embedding.data(), n3, kWidth);
      trace_.floats("coarse.mask", ws_.coarse_mask.data(), n3, kWidth);
      trace_.indices("coarse.sa_idx", groups.idx, n3, groups.k);
      trace_.pose("coarse", pose);
    }
    return pose;
  }

  // "Level 3": warp S_3 by the initial pose, RE3 = CV(warped S_3, R_3), relay the previous
  // pair's state onto the warped points, the peephole LSTM over x = [RE3, F_3], the mask
  // M3 over [E3, F_3], and the level-3 head.
  kernels::Pose level3(const kernels::Pose& pose_init, const PairState* state_in, RelayMode relay,
                       PairState& state_out) {
    const int n3 = S_.n[3], c3 = feature_width(3);
    kernels::warp_points(ws_.warped.data(), S_.xyz[3].data(), n3, pose_init);
    cost_volume("l3", w_.cv[3], 3, ws_.warped.data(),
                {S_.self_nbr[3].data(), config_.refine_k_self}, config_.refine_k_query);
    concat(ws_.x.data(), n3, ws_.cv_out.data(), kWidth, S_.feat[3].data(), c3);
    relay_state(state_in, relay);
    layers::lstm(state_out.cell.data(), ws_.embedding[3].data(), ws_.relay_cell.data(),
                 ws_.relay_hidden.data(), ws_.x.data(), kWidth + c3, n3, w_.lstm, ws_.arena.data(),
                 stage_threads(n3, threads_));
    std::copy(ws_.embedding[3].begin(), ws_.embedding[3].end(), state_out.hidden.begin());
    state_out.valid = true;
    concat(ws_.mask_in.data(), n3, ws_.embedding[3].data(), kWidth, S_.feat[3].data(), c3);
    mask_mlp(ws_.mask[3].data(), kWidth + c3, n3, w_.mask[3]);
    const kernels::Pose pose = kernels::compose_pose(
        head_residual(ws_.embedding[3].data(), ws_.mask[3].data(), n3, w_.head[3]), pose_init);
    if (trace_.on()) {
      trace_.floats("warped.l3", ws_.warped.data(), n3, 3);
      trace_.floats("relay.cell", ws_.relay_cell.data(), n3, kWidth);
      trace_.floats("relay.hidden", ws_.relay_hidden.data(), n3, kWidth);
      trace_.floats("lstm.cell", state_out.cell.data(), n3, kWidth);
      trace_.floats("lstm.hidden", ws_.embedding[3].data(), n3, kWidth);
      trace_.floats("mask.l3", ws_.mask[3].data(), n3, kWidth);
      trace_.pose("l3", pose);
    }
    return pose;
  }

  // "Levels 2, 1, 0": warp S_l by the pose of level l+1, RE_l = CV(warped S_l, R_l), upsample
  // E_{l+1} and M_{l+1} (CE, CM), the GRU over [CE; x = [RE_l, F_l]] gives E_l, the mask M_l
  // over [E_l, F_l, CM], and the level's head. One region: warp, kNN and every per-point part
  // first; barriers where the cost volume's next step gathers other points' rows; the GRU and
  // the mask per block of points; the head (a softmax over all points) after it.
  kernels::Pose refine_level(int l, const kernels::Pose& pose_above) {
    const auto L = sz(l);
    const std::string name = "l" + std::to_string(l);
    const int n = S_.n[L], kq = config_.refine_k_query;
    const Neighbours query{ws_.nbr_query.data(), kq};
    const Neighbours self{S_.self_nbr[L].data(), config_.refine_k_self};
    const Neighbours up{S_.up_nbr[L].data(), config_.upconv_k};
    const PointSet source{ws_.warped.data(), S_.feat[L].data(), n, feature_width(l)};
    const PointSet fine = S_.level(l);
    const PointSet coarse_e{S_.xyz[L + 1].data(), ws_.embedding[L + 1].data(), S_.n[L + 1], kWidth};
    const PointSet coarse_m{S_.xyz[L + 1].data(), ws_.mask[L + 1].data(), S_.n[L + 1], kWidth};
    const LevelArena a = level_arena(w_, config_, l, threads_);
    float* arena = ws_.arena.data();
    const layers::CostVolumeSteps cv(
        ws_.cv_out.data(), trace_.on() ? ws_.cv_embedding.data() : nullptr, source, R_.level(l),
        query, self, w_.cv[L], arena, arena + a.scratch, a.per_thread);
    // CE and CM over one shared (unwarped) neighbour search.
    const layers::SetUpconvSteps up_e(ws_.up_embedding.data(), fine, coarse_e, up,
                                      w_.up_embedding[L], arena + a.up_embedding, arena + a.scratch,
                                      a.per_thread);
    const layers::SetUpconvSteps up_m(ws_.up_mask.data(), fine, coarse_m, up, w_.up_mask[L],
                                      arena + a.up_mask, arena + a.scratch, a.per_thread);
    // The cost volume's last step and the GRU blocks share their items when its query blocks
    // are the GRU's row blocks (k_s = 4): then each thread's CV_i rows are its own.
    const bool same_blocks = layers::queries_per_block(self.k) == kernels::kRowBlock;
    std::atomic<int> next_attend_block{0};
    kernels::parallel_region(stage_threads(n, threads_), [&](kernels::Team& team) {
      team.for_share(n, [&](int i0, int i1) {
        float* p = ws_.warped.data() + 3 * sz(i0);
        kernels::warp_points(p, S_.xyz[L].data() + 3 * sz(i0), i1 - i0, pose_above);
        R_.knn(l).search(ws_.nbr_query.data() + sz(i0) * sz(kq), p, i1 - i0, kq, 1);
      });
      cv.point_parts(team);
      up_e.coarse_parts(team);
      up_m.coarse_parts(team);
      team.barrier();
      cv.attend(team, next_attend_block);
      up_e.pairs(team);
      up_m.pairs(team);
      team.barrier();
      cv.attended_parts(team);
      team.barrier();
      cv.aggregate(team);
      if (!same_blocks) team.barrier();
      float* scratch = arena + a.scratch + a.per_thread * sz(team.rank());
      team.for_each(layers::block_count(n, kernels::kRowBlock), [&](int b) {
        const int r0 = b * kernels::kRowBlock;
        gru_and_mask(l, r0, std::min(kernels::kRowBlock, n - r0), scratch);
      });
    });
    const kernels::Pose pose = kernels::compose_pose(
        head_residual(ws_.embedding[L].data(), ws_.mask[L].data(), n, w_.head[L]), pose_above);
    if (trace_.on()) {
      trace_cost_volume(name, n, query, self);
      trace_.floats("warped." + name, ws_.warped.data(), n, 3);
      trace_.indices("up." + name + ".idx", up.idx, n, up.k);
      trace_.floats("up." + name + ".embedding", ws_.up_embedding.data(), n, kWidth);
      trace_.floats("up." + name + ".mask", ws_.up_mask.data(), n, kWidth);
      trace_.floats("gru." + name, ws_.embedding[L].data(), n, kWidth);
      trace_.floats("mask." + name, ws_.mask[L].data(), n, kWidth);
      trace_.pose(name, pose);
    }
    return pose;
  }

 private:
  // CV(p, R_level; k_q, self): the k_q nearest reference points of each (warped) source point
  // p, then the attentive cost volume into ws.cv_out. `name` is the trace key.
  void cost_volume(const std::string& name, const layers::CostVolumeWeights& w, int level,
                   const float* p, const Neighbours& self, int k_query) {
    const auto L = sz(level);
    const int n = S_.n[L];
    R_.knn(level).search(ws_.nbr_query.data(), p, n, k_query, stage_threads(n, threads_));
    const Neighbours query{ws_.nbr_query.data(), k_query};
    const PointSet source{p, S_.feat[L].data(), n, feature_width(level)};
    layers::cost_volume(ws_.cv_out.data(), trace_.on() ? ws_.cv_embedding.data() : nullptr, source,
                        R_.level(level), query, self, w, ws_.arena.data(),
                        stage_threads(n, threads_));
    if (trace_.on()) trace_cost_volume(name, n, query, self);
  }
  void trace_cost_volume(const std::string& name, int n, const Neighbours& query,
                         const Neighbours& self) const {
    trace_.floats("cv." + name, ws_.cv_out.data(), n, kWidth);
    trace_.indices("cv." + name + ".query_idx", query.idx, n, query.k);
    trace_.indices("cv." + name + ".self_idx", self.idx, n, self.k);
    trace_.floats("cv." + name + ".embedding", ws_.cv_embedding.data(), n, kWidth);
  }

  // Rows [r0, r0 + rows) of level l (one block of kRowBlock): x = [RE_l, F_l], the GRU,
  // [E_l, F_l, CM] and the mask MLP, on one thread's scratch.
  void gru_and_mask(int l, int r0, int rows, float* scratch) {
    const auto L = sz(l);
    const int cl = feature_width(l), x_width = kWidth + cl, mask_width = 2 * kWidth + cl;
    const auto row = [&](const float* v, int width) { return v + sz(r0) * sz(width); };
    float* x = ws_.x.data() + sz(r0) * sz(x_width);
    float* embedding = ws_.embedding[L].data() + sz(r0) * kWidth;
    concat(x, rows, row(ws_.cv_out.data(), kWidth), kWidth, row(S_.feat[L].data(), cl), cl);
    layers::gru_rows(embedding, row(ws_.up_embedding.data(), kWidth), x, x_width, rows, w_.gru[L],
                     scratch);
    float* mask_in = ws_.mask_in.data() + sz(r0) * sz(mask_width);
    concat(mask_in, rows, embedding, kWidth, row(S_.feat[L].data(), cl), cl,
           row(ws_.up_mask.data(), kWidth), kWidth);
    kernels::mlp(ws_.mask[L].data() + sz(r0) * kWidth, kWidth, mask_in, mask_width, rows,
                 w_.mask[L], kernels::Activation::kRelu, scratch);
  }

  // "Motion information relay": the previous pair's (c, E) on R_3, gathered by each warped p_i;
  // c' = E' = 0 for the first pair of a sequence (or with temporal off).
  void relay_state(const PairState* state_in, RelayMode relay) {
    const int n3 = S_.n[3];
    if (state_in == nullptr || !state_in->valid) {
      std::fill(ws_.relay_cell.begin(), ws_.relay_cell.end(), 0.f);
      std::fill(ws_.relay_hidden.begin(), ws_.relay_hidden.end(), 0.f);
      return;
    }
    R_.knn(3).search(ws_.relay_nbr.data(), ws_.warped.data(), n3, config_.relay_k,
                     stage_threads(n3, threads_));
    const Neighbours nbr{ws_.relay_nbr.data(), config_.relay_k};
    if (relay == RelayMode::kNearest) {
      layers::relay_nearest(ws_.relay_cell.data(), n3, state_in->cell.data(), nbr);
      layers::relay_nearest(ws_.relay_hidden.data(), n3, state_in->hidden.data(), nbr);
    } else {
      const PointSet cell_ref{R_.xyz[3].data(), state_in->cell.data(), R_.n[3], kWidth};
      const PointSet hidden_ref{R_.xyz[3].data(), state_in->hidden.data(), R_.n[3], kWidth};
      layers::relay_learned(ws_.relay_cell.data(), ws_.warped.data(), n3, cell_ref, nbr,
                            w_.relay_cell, ws_.arena.data());
      layers::relay_learned(ws_.relay_hidden.data(), ws_.warped.data(), n3, hidden_ref, nbr,
                            w_.relay_hidden, ws_.arena.data());
    }
    trace_.indices("relay.idx", nbr.idx, n3, nbr.k);
  }

  // A level's mask MLP over the concatenation in ws.mask_in (in_width columns).
  void mask_mlp(float* out, int in_width, int rows, const kernels::Mlp& m) {
    kernels::mlp_parallel(out, kWidth, ws_.mask_in.data(), in_width, rows, m,
                          kernels::Activation::kRelu, ws_.arena.data(),
                          stage_threads(rows, threads_));
  }

  const FramePyramid& S_;
  const FramePyramid& R_;
  const NetworkWeights& w_;
  const ModelConfig& config_;
  Workspace& ws_;
  const Tracer& trace_;
  int threads_;
};

}  // namespace

void PairState::allocate(const ModelConfig& config) {
  cell.assign(sz(config.levels[3].points) * kWidth, 0.f);
  hidden.assign(cell.size(), 0.f);
  valid = false;
}

void Workspace::allocate(const ModelConfig& c, const NetworkWeights& w, int threads) {
  num_threads = threads;
  const int n0 = c.levels[0].points, n2 = c.levels[2].points, n3 = c.levels[3].points;
  std::size_t max_query = sz(n2) * sz(c.coarse_k_query), max_x = 0;
  std::size_t max_mask_in = sz(n3) * sz(w.coarse_mask.in());
  std::size_t arena_floats = kernels::fps_workspace_floats(c.num_points);
  auto need = [&](std::size_t floats) { arena_floats = std::max(arena_floats, floats); };
  // build_pyramid: level 0's set abstraction beside the FPS's workspace.
  need(pyramid_level0_offset(c) +
       layers::set_abstraction_workspace_floats(w.pyramid[0], c.levels[0].k, threads));
  for (int l = 0; l < 4; ++l) {
    const auto L = sz(l);
    const int nl = c.levels[L].points, cl = feature_width(l);
    max_query = std::max(max_query, sz(nl) * sz(c.refine_k_query));
    max_x = std::max(max_x, sz(nl) * sz(kWidth + cl));
    max_mask_in = std::max(max_mask_in, sz(nl) * sz(w.mask[L].in()));
    need(layers::set_abstraction_workspace_floats(w.pyramid[L], c.levels[L].k, threads));
    need(layers::cost_volume_workspace_floats(w.cv[L], nl, nl, c.refine_k_query, c.refine_k_self,
                                              threads));
    need(kernels::mlp_parallel_scratch_floats(w.mask[L], threads));
    if (l < 3) need(level_arena(w, c, l, threads).total);  // refine_level's region
  }
  // The coarse estimate: CV2 at level 2, the set abstraction onto level 3, its mask.
  need(layers::cost_volume_workspace_floats(w.cv_coarse, n2, n2, c.coarse_k_query, c.coarse_k_self,
                                            threads));
  need(layers::set_abstraction_workspace_floats(w.coarse_sa, c.coarse_sa_k, threads));
  need(kernels::mlp_parallel_scratch_floats(w.coarse_mask, threads));
  need(layers::lstm_workspace_floats(n3, kWidth + feature_width(3)));
  need(layers::relay_workspace_floats(n3, c.relay_k));

  nbr_query.assign(max_query, 0);
  relay_nbr.assign(sz(n3) * sz(c.relay_k), 0);
  warped.assign(sz(n0) * 3, 0.f);
  cv_out.assign(sz(n0) * kWidth, 0.f);
  cv_embedding.assign(sz(n0) * kWidth, 0.f);
  coarse_embedding.assign(sz(n3) * kWidth, 0.f);
  coarse_mask.assign(sz(n3) * kWidth, 0.f);
  x.assign(max_x, 0.f);
  relay_cell.assign(sz(n3) * kWidth, 0.f);
  relay_hidden.assign(sz(n3) * kWidth, 0.f);
  for (std::size_t l = 0; l < 4; ++l) {
    embedding[l].assign(sz(c.levels[l].points) * kWidth, 0.f);
    mask[l].assign(sz(c.levels[l].points) * kWidth, 0.f);
  }
  up_embedding.assign(sz(n0) * kWidth, 0.f);
  up_mask.assign(sz(n0) * kWidth, 0.f);
  mask_in.assign(max_mask_in, 0.f);
  arena.assign(arena_floats, 0.f);
}

namespace {

// The groups of centroids [c0, c0 + count) of level l (l = 0: in the points themselves).
void group_block(FramePyramid& f, const ModelConfig& config, int l, int c0, int count) {
  const auto L = sz(l);
  const LevelConfig& level = config.levels[L];
  std::int32_t* groups = f.groups[L].data() + sz(c0) * sz(level.k);
  const float* centroids = f.xyz[L].data() + 3 * sz(c0);
  if (level.grouping == Grouping::kKnn)
    f.knn(l - 1).search(groups, centroids, count, level.k, 1);
  else
    f.ball[L].search(groups, centroids, count, level.radius, level.k, 1);
}

// Level l >= 1's groups and features F_l, this thread's blocks (layers::set_abstraction's): each
// block's groups are searched by the thread that abstracts them, so no barrier between.
void abstract_level(FramePyramid& f, const NetworkWeights& weights, const ModelConfig& config,
                    int l, Workspace& ws, kernels::Team& team) {
  const auto L = sz(l);
  const LevelConfig& level = config.levels[L];
  const int per_block = layers::queries_per_block(level.k);
  team.for_each(layers::block_count(f.n[L], per_block), [&](int b) {
    const int c0 = b * per_block;
    group_block(f, config, l, c0, std::min(per_block, f.n[L] - c0));
  });
  const PointSet grouped{f.xyz[L - 1].data(), f.feat[L - 1].data(), f.n[L - 1],
                         feature_width(l - 1)};
  layers::set_abstraction(f.feat[L].data(), f.xyz[L].data(), f.n[L], grouped,
                          {f.groups[L].data(), level.k}, weights.pyramid[L], ws.arena.data(), team);
}

// One neighbour table of the source (decisions 5, 6 and 12): the k nearest points in `grid` of
// each of the m queries.
struct NeighbourTable {
  const kernels::GridKnn* grid = nullptr;
  std::int32_t* out = nullptr;
  const float* queries = nullptr;
  int m = 0, k = 0;
};
// Queries a claimed block of a table (its result depends on the block alone).
constexpr int kTableBlock = 128;

}  // namespace

// docs/network.md "Point feature pyramid": FPS centroids of the level below, grouping, MLP, max.
// One region: one thread samples every level (FPS is serial: a pick costs less than a barrier)
// while another bins the points and then groups and abstracts level 0 block by block behind the
// level-0 FPS (the first thread joins after its chain); then the grids over the levels, and
// level by level the groups and features of levels 1-3, a barrier between levels (a level groups
// all of the features below); the frame's own neighbour tables after level 3, in blocks any
// thread claims, the first item being level 3's table and then the pair's level 3 (Level3Job).
void build_pyramid(FramePyramid& f, const NetworkWeights& weights, const ModelConfig& config,
                   bool source_neighbourhoods, Workspace& ws, const Tap* tap, Level3Job* level3) {
  const Tracer trace(tap);
  auto ball = [&](int l) { return config.levels[sz(l)].grouping == Grouping::kBall; };
  const LevelConfig& level0 = config.levels[0];
  if (level3 != nullptr && !source_neighbourhoods)
    throw std::invalid_argument(
        "dslo::network::build_pyramid: a level-3 job needs the source's neighbourhoods");
  // Decision 5: CV step-2 neighbours on the unwarped source; decision 6: upconv neighbours;
  // decision 12: the coarse estimate's own tables where they are not the same search. Level 3's
  // self neighbours first (item 0 below).
  std::array<NeighbourTable, 10> tables;
  int table_count = 0, table_blocks = 0;
  auto add_table = [&](const kernels::GridKnn& grid, std::vector<std::int32_t>& out, int l, int k) {
    tables[sz(table_count++)] = {&grid, out.data(), f.xyz[sz(l)].data(), f.n[sz(l)], k};
  };
  add_table(f.knn(3), f.self_nbr[3], 3, config.refine_k_self);
  for (int l = 0; l < 3; ++l) {
    add_table(f.knn(l), f.self_nbr[sz(l)], l, config.refine_k_self);
    add_table(f.knn(l + 1), f.up_nbr[sz(l)], l, config.upconv_k);
  }
  if (config.coarse_k_self != config.refine_k_self)
    add_table(f.knn(2), f.coarse_self_nbr, 2, config.coarse_k_self);
  if (config.levels[3].grouping != Grouping::kKnn || config.levels[3].k != config.coarse_sa_k)
    add_table(f.knn(2), f.coarse_sa_groups, 3, config.coarse_sa_k);
  for (int t = 1; t < table_count; ++t)
    table_blocks += layers::block_count(tables[sz(t)].m, kTableBlock);
  std::atomic<int> level0_picked{0}, grid0_ready{0}, next_level0_block{0}, next_table_item{0};
  kernels::parallel_region(stage_threads(f.n[0], ws.num_threads), [&](kernels::Team& team) {
    team.single(0, [&] {
      for (int l = 0; l < 4; ++l) {
        const auto L = sz(l);
        const float* xyz_in = l == 0 ? f.points.data() : f.xyz[L - 1].data();
        const int n_in = l == 0 ? f.num_points : f.n[L - 1];
        kernels::fps(f.fps_idx[L].data(), xyz_in, n_in, f.n[L], ws.arena.data(), 1, f.xyz[L].data(),
                     l == 0 ? &level0_picked : nullptr);
      }
    });
    team.single(team.size() - 1, [&] {
      f.grid[0].set_points(f.points.data(), f.num_points);
      if (ball(0)) f.ball[0].set_points(f.points.data(), f.num_points);  // reserved: no allocation
      grid0_ready.store(1, std::memory_order_release);
    });
    // Level 0's groups and features, block by block as soon as the FPS has picked the block's
    // centroids (and the grid is binned): the other thread starts on them while the FPS chain
    // runs, and the FPS thread joins when it is done.
    float* sa0_workspace =
        ws.arena.data() + pyramid_level0_offset(config) +
        layers::set_abstraction_thread_floats(weights.pyramid[0], level0.k) * sz(team.rank());
    const int per_block = layers::queries_per_block(level0.k);
    team.for_each_claimed(next_level0_block, layers::block_count(f.n[0], per_block), [&](int b) {
      const int c0 = b * per_block, count = std::min(per_block, f.n[0] - c0);
      if (!team.wait_until(grid0_ready, 1) || !team.wait_until(level0_picked, c0 + count)) return;
      group_block(f, config, 0, c0, count);
      layers::set_abstraction_block(f.feat[0].data(), f.xyz[0].data(), f.n[0],
                                    PointSet{f.points.data(), f.points.data(), f.num_points, 3},
                                    {f.groups[0].data(), level0.k}, weights.pyramid[0], b,
                                    sa0_workspace);
    });
    team.barrier();
    team.for_each(4, [&](int l) {  // the grid (and ball set) over level l
      const auto L = sz(l);
      f.grid[L + 1].set_points(f.xyz[L].data(), f.n[L]);
      if (l < 3 && ball(l + 1)) f.ball[L + 1].set_points(f.xyz[L].data(), f.n[L]);
    });
    for (int l = 1; l < 4; ++l) {
      team.barrier();
      abstract_level(f, weights, config, l, ws, team);
    }
    if (!source_neighbourhoods) return;
    // The source's neighbour tables in blocks, claimed by whichever thread is free; item 0 is
    // level 3's own table and then the level-3 job, which reads every level's features: so with
    // a job the level-3 set abstraction must be complete first (and the arena free).
    if (level3 != nullptr) team.barrier();
    team.for_each_claimed(next_table_item, 1 + table_blocks, [&](int item) {
      if (item == 0) {
        const NeighbourTable& t = tables[0];
        t.grid->search(t.out, t.queries, t.m, t.k, 1);
        if (level3 != nullptr) {
          Stopwatch clock;
          PairForward pair(f, *level3->reference, weights, config, ws, trace, 1);
          level3->pose =
              pair.level3(level3->init, level3->state_in, level3->relay, *level3->state_out);
          level3->ms = clock.lap();
        }
        return;
      }
      int b = item - 1, t = 1;
      while (b >= layers::block_count(tables[sz(t)].m, kTableBlock))
        b -= layers::block_count(tables[sz(t++)].m, kTableBlock);
      const NeighbourTable& table = tables[sz(t)];
      const int q0 = b * kTableBlock, count = std::min(kTableBlock, table.m - q0);
      table.grid->search(table.out + sz(q0) * sz(table.k), table.queries + 3 * sz(q0), count,
                         table.k, 1);
    });
  });
  f.has_source_neighbourhoods = source_neighbourhoods;
  if (source_neighbourhoods) {
    if (config.coarse_k_self == config.refine_k_self) f.coarse_self_nbr = f.self_nbr[2];
    if (config.levels[3].grouping == Grouping::kKnn && config.levels[3].k == config.coarse_sa_k)
      f.coarse_sa_groups = f.groups[3];
  }
  if (trace.on())
    for (int l = 0; l < 4; ++l) {
      const auto L = sz(l);
      const std::string name = "pyramid.l" + std::to_string(l);
      trace.floats(name + ".xyz", f.xyz[L].data(), f.n[L], 3);
      trace.floats(name + ".features", f.feat[L].data(), f.n[L], feature_width(l));
      trace.indices(name + ".fps_idx", f.fps_idx[L].data(), 1, f.n[L]);
      trace.indices(name + ".group_idx", f.groups[L].data(), f.n[L], config.levels[L].k);
    }
  f.valid = true;
}

kernels::Pose run_pair(const FramePyramid& S, const FramePyramid& R, const kernels::Pose* init,
                       const PairState* state_in, RelayMode relay, const NetworkWeights& w,
                       const ModelConfig& config, PairState& state_out, Workspace& ws,
                       PairTimings& timings, const Tap* tap) {
  const Tracer trace(tap);
  PairForward pair(S, R, w, config, ws, trace, ws.num_threads);
  Stopwatch clock;
  // docs/network.md "Initial pose": the coarse estimate, or (q0, t0) from sequential
  // initialisation.
  kernels::Pose pose = init == nullptr ? pair.coarse_estimate() : *init;
  timings.coarse = init == nullptr ? clock.lap() : (clock.lap(), 0.0);
  pose = pair.level3(pose, state_in, relay, state_out);
  timings.level3 = clock.lap();
  return run_levels(S, R, pose, w, config, ws, timings, tap);
}

kernels::Pose run_levels(const FramePyramid& S, const FramePyramid& R,
                         const kernels::Pose& pose_level3, const NetworkWeights& w,
                         const ModelConfig& config, Workspace& ws, PairTimings& timings,
                         const Tap* tap) {
  const Tracer trace(tap);
  PairForward pair(S, R, w, config, ws, trace, ws.num_threads);
  Stopwatch clock;
  kernels::Pose pose = pose_level3;
  for (const int l : {2, 1, 0}) {
    pose = pair.refine_level(l, pose);
    (l == 2 ? timings.level2 : l == 1 ? timings.level1 : timings.level0) = clock.lap();
  }
  return pose;
}

}  // namespace dslo::network
