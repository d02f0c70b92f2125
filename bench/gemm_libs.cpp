// dslo_gemm_libs: oneDNN and libxsmm against Eigen at the frame's own product shapes (issue 15:
// "measure them against Eigen at the network's shapes before choosing"; bench/PROFILE.md
// section 9). A comparison: its eigen columns are Eigen's product in any build (their Dense has
// no weight_t); the library runs libxsmm where built with it (PROFILE.md section 10).
//
// Every distinct shape of frame_gemms() (one steady-state frame, first layers split) is run the
// way the engine runs it: the rows cut into the shape's block_rows, one product call a block,
// the blocks serially at 1 thread and in a kernels::parallel_for() of the team at 2 threads
// (serial products stay serial), as bench/gemm_rate.cpp does. Each product computes what an MLP
// layer of the engine computes:
//   = products:  Y = relu(X W^T + b)            (kernels::dense, kRelu, with a bias)
//   += products: Y = relu(Y + X W^T), no bias   (kernels::linear accumulate + activate, the split
//                                                pair parts)
// The engine's sigmoid / tanh gates and the bias-less split parts are counted with the same
// bias + ReLU epilogue here (the same for every column).
//   eigen: kernels::dense / linear + activate, exactly the engine's calls.
//   eigen-gemm: kernels::linear alone (no bias, no activation): what gemm_rate.cpp times for
//          dslo_bench's bound; not the same output, so not compared.
//   dnnl:  a oneDNN matmul primitive per block size (the full block and the tail), weights
//          reordered once into the primitive's own layout (format_tag::any) outside the timing,
//          bias and ReLU (sum + ReLU for +=) as post-ops, user-provided scratchpad one a thread;
//          created while omp_get_max_threads() is 1, so that each call runs on its caller's thread.
//   xsmm:  a libxsmm JIT kernel per block size (libxsmm_smmdispatch, column-major: Y^T = Wt^T X^T
//          with Wt = W^T stored row-major once outside the timing, beta 0 or 1), then the same
//          bias + ReLU pass as kernels::dense (1.17's fused bias/activation is not for fp32 SMMs).
//   dnnl-whole: (for reference, not the engine's blocking) one oneDNN matmul over all rows,
//          with oneDNN's own OpenMP threads (as many as the run's thread count).
//   dnnl-bf16: (optional, --bf16; NOT for now: the issue wants no reduced precision before the
//          fp32 targets) the dnnl column with bf16 X and W (X converted outside the timing, so
//          optimistic), f32 accumulation and output.
// Per shape the columns are interleaved rep by rep (the order rotated each rep), so their
// ratios are side by side; a shape's time is the median of its reps.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "alloc_counter.hpp"
#include "common/stats.hpp"
#include "dslo/model.hpp"
#include "frame_gemms.hpp"
#include "kernels/dense.hpp"
#include "kernels/parallel.hpp"

#if defined(DSLO_HAVE_DNNL)
#include <oneapi/dnnl/dnnl.hpp>
#endif
#if defined(DSLO_HAVE_XSMM)
#include <libxsmm.h>
#endif

namespace {

using dslo::bench::Gemm;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

std::size_t zu(std::int64_t v) { return static_cast<std::size_t>(v < 0 ? 0 : v); }

void fill(std::vector<float>& v, float phase, float scale) {
  for (std::size_t i = 0; i < v.size(); ++i)
    v[i] = scale * (0.25f + 0.5f * std::sin(phase + 0.37f * static_cast<float>(i % 1021)));
}

// The bias + ReLU pass of kernels::dense (one pass over the output).
void bias_relu(float* y, int ld_y, int rows, int cols, const float* bias) {
  for (int r = 0; r < rows; ++r) {
    float* row = y + zu(r) * zu(ld_y);
    for (int c = 0; c < cols; ++c) row[c] = std::max(row[c] + bias[c], 0.f);
  }
}

struct Options {
  std::vector<int> threads{1, 2};
  int warmup = 3, reps = 15;
  bool whole = true, bf16 = false;
  std::string weights;
  int top = 15;
};

enum Col { kEigen, kEigenGemm, kDnnl, kXsmm, kDnnlWhole, kDnnlBf16, kCols };
const char* const kColName[kCols] = {"eigen", "eigen-gemm", "dnnl",
                                     "xsmm",  "dnnl-whole", "dnnl-bf16"};

// One shape's operands and each column's prepared state.
class ShapeBench {
 public:
  ShapeBench(const Gemm& g, const Options& o) : g_(g), o_(o) {
    rows_ = static_cast<int>(g.rows);
    block_ = std::max(1, g.block_rows);
    blocks_ = (rows_ + block_ - 1) / block_;
    tail_ = rows_ - (blocks_ - 1) * block_;
    x_.resize(zu(rows_) * zu(g.in));
    w_.resize(zu(g.out) * zu(g.layer_in));
    bias_.resize(zu(g.out));
    fill(x_, 0.1f, 1.f);
    fill(w_, 0.7f, 1.f / std::sqrt(static_cast<float>(g.in)));
    fill(bias_, 1.3f, 0.1f);
    for (auto& y : y_) y.assign(zu(rows_) * zu(g.out), 0.f);
    weight_ = dslo::kernels::Dense{w_.data() + g.col0, g.accumulate ? nullptr : bias_.data(), g.out,
                                   g.in, g.layer_in};
    bare_ = dslo::kernels::Dense{w_.data() + g.col0, nullptr, g.out, g.in, g.layer_in};
#if defined(DSLO_HAVE_DNNL)
    prepare_dnnl();
#endif
#if defined(DSLO_HAVE_XSMM)
    prepare_xsmm();
#endif
  }

  [[nodiscard]] bool has(Col c) const {
    switch (c) {
      case kEigen:
      case kEigenGemm:
        return true;
      case kDnnl:
      case kDnnlWhole:
#if defined(DSLO_HAVE_DNNL)
        return c == kDnnl || o_.whole;
#else
        return false;
#endif
      case kDnnlBf16:
#if defined(DSLO_HAVE_DNNL)
        return o_.bf16 && bf16_ok_;
#else
        return false;
#endif
      case kXsmm:
#if defined(DSLO_HAVE_XSMM)
        return true;
#else
        return false;
#endif
      case kCols:
        break;
    }
    return false;
  }

  /// Prepares what depends on the run's thread count (dnnl-whole's primitive).
  void set_threads(int threads) {
    threads_ = threads;
#if defined(DSLO_HAVE_DNNL)
    if (o_.whole) prepare_dnnl_whole();
#endif
  }

  /// The whole product of column c, as the engine would run it at threads_.
  void run(Col c) {
    if (c == kDnnlWhole) {
#if defined(DSLO_HAVE_DNNL)
      omp_set_num_threads(threads_);
      whole_.exec(0);
      omp_set_num_threads(1);
#endif
      return;
    }
    auto body = [&](int b, int thread) { block(c, b, thread); };
    if (g_.parallel && threads_ > 1) {
      dslo::kernels::parallel_for(blocks_, threads_, body);
    } else {
      for (int b = 0; b < blocks_; ++b) body(b, 0);
    }
  }

  /// Zeroes column c's output (the += products: keep the sums bounded; untimed).
  void reset(Col c) { std::fill(y_[c].begin(), y_[c].end(), 0.f); }
  [[nodiscard]] const std::vector<float>& y(Col c) const { return y_[c]; }

  [[nodiscard]] std::string notes() const { return notes_; }
  [[nodiscard]] int blocks() const { return blocks_; }

#if defined(DSLO_HAVE_DNNL)
  /// Determinism: the blocks run by primitives created while omp_get_max_threads() == 2 and
  /// executed outside any region (so oneDNN may use 2 threads inside one block), against y(kDnnl)
  /// of the 1-thread primitives. Returns the number of differing floats.
  std::int64_t dnnl_thread_dependence() {
    omp_set_num_threads(2);
    std::vector<float> y2(y_[kDnnl].size(), 0.f);
    {
      DnnlBlocked p2;
      p2.prepare(*this, y2, dnnl::memory::data_type::f32, /*user_scratchpad=*/true);
      for (int b = 0; b < blocks_; ++b) p2.exec(b, 0);
    }
    omp_set_num_threads(1);
    std::int64_t differ = 0;
    for (std::size_t i = 0; i < y2.size(); ++i)
      differ += std::memcmp(&y2[i], &y_[kDnnl][i], sizeof(float)) != 0 ? 1 : 0;
    return differ;
  }
  /// Heap allocations of one blocked oneDNN product with the library's own scratchpad (the
  /// default mode), after one warm-up run.
  long dnnl_library_scratchpad_allocations() {
    std::vector<float> y2(y_[kDnnl].size(), 0.f);
    DnnlBlocked p;
    p.prepare(*this, y2, dnnl::memory::data_type::f32, /*user_scratchpad=*/false);
    for (int b = 0; b < blocks_; ++b) p.exec(b, 0);
    dslo::test::start_counting_allocations();
    for (int b = 0; b < blocks_; ++b) p.exec(b, 0);
    return dslo::test::stop_counting_allocations();
  }
  [[nodiscard]] std::size_t dnnl_scratchpad_bytes() const { return dnnl_.scratchpad_bytes; }
  [[nodiscard]] std::string dnnl_impl() const { return dnnl_.impl; }
#endif

 private:
  void block(Col c, int b, int thread) {
    const int r0 = b * block_, n = std::min(block_, rows_ - r0);
    const float* xb = x_.data() + zu(r0) * zu(g_.in);
    float* yb = y_[c].data() + zu(r0) * zu(g_.out);
    switch (c) {
      case kEigen:
        if (g_.accumulate) {
          dslo::kernels::linear(yb, g_.out, xb, g_.in, n, weight_, true);
          dslo::kernels::activate(yb, g_.out, n, g_.out, dslo::kernels::Activation::kRelu);
        } else {
          dslo::kernels::dense(yb, g_.out, xb, g_.in, n, weight_, dslo::kernels::Activation::kRelu);
        }
        break;
      case kEigenGemm:
        dslo::kernels::linear(yb, g_.out, xb, g_.in, n, bare_, g_.accumulate);
        break;
      case kDnnl:
#if defined(DSLO_HAVE_DNNL)
        dnnl_.exec(b, thread);
#endif
        break;
      case kDnnlBf16:
#if defined(DSLO_HAVE_DNNL)
        bf16_.exec(b, thread);
#endif
        break;
      case kXsmm:
#if defined(DSLO_HAVE_XSMM)
      {
        const libxsmm_smmfunction k = n == block_ ? xsmm_full_ : xsmm_tail_;
        // Column-major: C (out x n, ldc out) = A (out x in, lda out: Wt) * B (in x n, ldb in: X).
        k(wt_.data(), xb, yb);
        if (g_.accumulate)
          dslo::kernels::activate(yb, g_.out, n, g_.out, dslo::kernels::Activation::kRelu);
        else
          bias_relu(yb, g_.out, n, g_.out, bias_.data());
      }
#endif
      break;
      case kDnnlWhole:
      case kCols:
        break;
    }
    (void)xb;
    (void)yb;
    (void)thread;
  }

#if defined(DSLO_HAVE_DNNL)
  // Blocked oneDNN matmuls: one primitive per block size, memory objects per block, one
  // scratchpad and stream per thread.
  struct DnnlBlocked {
    dnnl::engine eng{dnnl::engine::kind::cpu, 0};
    struct Prim {
      dnnl::matmul prim;
      dnnl::memory weights, bias;
    };
    Prim full, tail;
    std::vector<dnnl::memory> src, dst;  // per block
    std::vector<dnnl::memory> scratch;   // per thread
    std::vector<dnnl::stream> streams;   // per thread
    std::vector<std::uint16_t> xb16;     // X in bf16, for dnnl-bf16
    int blocks = 0, block = 0;
    bool user_scratchpad = true;
    std::size_t scratchpad_bytes = 0;
    std::string impl;

    Prim make(const ShapeBench& s, int m, dnnl::memory::data_type dt, bool user_sp) {
      using md = dnnl::memory::desc;
      using dtp = dnnl::memory::data_type;
      const Gemm& g = s.g_;
      const md src_md({m, g.in}, dt, {g.in, 1});
      const md w_any({g.in, g.out}, dt, dnnl::memory::format_tag::any);
      const md dst_md({m, g.out}, dtp::f32, {g.out, 1});
      const md bias_md({1, g.out}, dtp::f32, {g.out, 1});
      dnnl::post_ops ops;
      if (g.accumulate) ops.append_sum(1.f);
      ops.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
      dnnl::primitive_attr attr;
      attr.set_post_ops(ops);
      if (user_sp) attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
      const dnnl::matmul::desc d = g.accumulate
                                       ? dnnl::matmul::desc(src_md, w_any, dst_md)
                                       : dnnl::matmul::desc(src_md, w_any, bias_md, dst_md);
      const dnnl::matmul::primitive_desc pd(d, attr, eng);
      Prim p;
      p.prim = dnnl::matmul(pd);
      scratchpad_bytes = std::max(scratchpad_bytes, pd.scratchpad_desc().get_size());
      impl = pd.impl_info_str();
      // The weights, once (an engine's load time): W (out, layer_in) row-major, columns
      // [col0, col0 + in), seen as (in, out) with strides (1, layer_in); converted to bf16 first
      // for the bf16 column.
      dnnl::stream st(eng);
      const md w_user({g.in, g.out}, dtp::f32, {1, g.layer_in});
      dnnl::memory wu(w_user, eng, const_cast<float*>(s.w_.data() + g.col0));
      p.weights = dnnl::memory(pd.weights_desc(), eng);
      dnnl::reorder(wu, p.weights).execute(st, wu, p.weights);
      if (!g.accumulate) {
        p.bias = dnnl::memory(bias_md, eng);
        std::memcpy(p.bias.get_data_handle(), s.bias_.data(), zu(g.out) * sizeof(float));
      }
      st.wait();
      return p;
    }

    void prepare(ShapeBench& s, std::vector<float>& y, dnnl::memory::data_type dt, bool user_sp) {
      using md = dnnl::memory::desc;
      const Gemm& g = s.g_;
      blocks = s.blocks_;
      block = s.block_;
      user_scratchpad = user_sp;
      full = make(s, s.block_, dt, user_sp);
      if (s.tail_ != s.block_) tail = make(s, s.tail_, dt, user_sp);
      const float* x = s.x_.data();
      if (dt == dnnl::memory::data_type::bf16) {
        // X in bf16 (round to nearest even), converted here, outside the timing.
        xb16.resize(s.x_.size());
        for (std::size_t i = 0; i < s.x_.size(); ++i) {
          std::uint32_t u = 0;
          std::memcpy(&u, &s.x_[i], sizeof u);
          u += 0x7fffu + ((u >> 16) & 1u);
          xb16[i] = static_cast<std::uint16_t>(u >> 16);
        }
      }
      for (int b = 0; b < blocks; ++b) {
        const int r0 = b * block, n = std::min(block, s.rows_ - r0);
        void* xp = dt == dnnl::memory::data_type::bf16
                       ? static_cast<void*>(xb16.data() + zu(r0) * zu(g.in))
                       : static_cast<void*>(const_cast<float*>(x + zu(r0) * zu(g.in)));
        src.emplace_back(md({n, g.in}, dt, {g.in, 1}), eng, xp);
        dst.emplace_back(md({n, g.out}, dnnl::memory::data_type::f32, {g.out, 1}), eng,
                         y.data() + zu(r0) * zu(g.out));
      }
      for (int t = 0; t < 2; ++t) {
        streams.emplace_back(eng);
        if (user_sp)
          scratch.emplace_back(
              md({static_cast<dnnl::memory::dim>(std::max<std::size_t>(scratchpad_bytes, 1))},
                 dnnl::memory::data_type::u8, {1}),
              eng);
      }
    }

    // The C API with the arguments on the stack (the C++ execute() builds an unordered_map).
    void exec(int b, int thread) {
      const bool is_tail = b == blocks - 1 && tail.prim;
      const Prim& p = is_tail ? tail : full;
      dnnl_exec_arg_t args[6];
      int nargs = 0;
      args[nargs++] = {DNNL_ARG_SRC, src[zu(b)].get()};
      args[nargs++] = {DNNL_ARG_WEIGHTS, p.weights.get()};
      if (p.bias) args[nargs++] = {DNNL_ARG_BIAS, p.bias.get()};
      args[nargs++] = {DNNL_ARG_DST, dst[zu(b)].get()};
      if (user_scratchpad) args[nargs++] = {DNNL_ARG_SCRATCHPAD, scratch[zu(thread)].get()};
      const dnnl_status_t st =
          dnnl_primitive_execute(p.prim.get(), streams[zu(thread)].get(), nargs, args);
      if (st != dnnl_success) throw std::runtime_error("dnnl_primitive_execute failed");
    }
  };

  void prepare_dnnl() {
    omp_set_num_threads(1);  // each block's primitive runs on its caller's thread
    dnnl_.prepare(*this, y_[kDnnl], dnnl::memory::data_type::f32, true);
    if (o_.bf16) {
      try {
        bf16_.prepare(*this, y_[kDnnlBf16], dnnl::memory::data_type::bf16, true);
        bf16_ok_ = true;
      } catch (const dnnl::error& e) {
        notes_ += std::string(" bf16: ") + e.what();
      }
    }
  }

  // One primitive over all rows (M = rows), created and run with `threads_` OpenMP threads.
  struct DnnlWhole {
    DnnlBlocked inner;
    void prepare(ShapeBench& s, int threads) {
      omp_set_num_threads(threads);
      inner = DnnlBlocked();
      const int saved_block = s.block_, saved_blocks = s.blocks_, saved_tail = s.tail_;
      s.block_ = s.rows_;
      s.blocks_ = 1;
      s.tail_ = s.rows_;
      inner.prepare(s, s.y_[kDnnlWhole], dnnl::memory::data_type::f32, true);
      s.block_ = saved_block;
      s.blocks_ = saved_blocks;
      s.tail_ = saved_tail;
      omp_set_num_threads(1);
    }
    void exec(int thread) { inner.exec(0, thread); }
  };
  void prepare_dnnl_whole() { whole_.prepare(*this, threads_); }

  DnnlBlocked dnnl_, bf16_;
  DnnlWhole whole_;
  bool bf16_ok_ = false;
#endif

#if defined(DSLO_HAVE_XSMM)
  void prepare_xsmm() {
    // Wt = W[:, col0:col0+in]^T, (in, out) row-major: column-major (out x in), lda = out.
    wt_.resize(zu(g_.in) * zu(g_.out));
    for (int o = 0; o < g_.out; ++o)
      for (int i = 0; i < g_.in; ++i)
        wt_[zu(i) * zu(g_.out) + zu(o)] = w_[zu(o) * zu(g_.layer_in) + zu(g_.col0 + i)];
    const libxsmm_blasint m = g_.out, k = g_.in, lda = g_.out, ldb = g_.in, ldc = g_.out;
    const float alpha = 1.f, beta = g_.accumulate ? 1.f : 0.f;
    const int flags = LIBXSMM_GEMM_FLAG_NONE, prefetch = LIBXSMM_PREFETCH_NONE;
    auto dispatch = [&](int n) {
      const libxsmm_blasint nn = n;
      const libxsmm_smmfunction f =
          libxsmm_smmdispatch(m, nn, k, &lda, &ldb, &ldc, &alpha, &beta, &flags, &prefetch);
      if (f == nullptr)
        throw std::runtime_error("libxsmm_smmdispatch: no kernel for M=" + std::to_string(m) +
                                 " N=" + std::to_string(n) + " K=" + std::to_string(k));
      return f;
    };
    xsmm_full_ = dispatch(block_);
    xsmm_tail_ = tail_ == block_ ? xsmm_full_ : dispatch(tail_);
  }
  std::vector<float> wt_;
  libxsmm_smmfunction xsmm_full_ = nullptr, xsmm_tail_ = nullptr;
#endif

  Gemm g_;
  const Options& o_;
  int rows_ = 0, block_ = 1, blocks_ = 1, tail_ = 1, threads_ = 1;
  std::vector<float> x_, w_, bias_;
  std::vector<float> y_[kCols];
  dslo::kernels::Dense weight_, bare_;
  std::string notes_;
};

struct Distinct {
  Gemm g;
  int count = 0;
  double flops_each = 0;
};

struct Row {
  Distinct d;
  int threads = 1;
  double ms[kCols] = {};
  bool has[kCols] = {};
  double err[kCols] = {};  // max |y - y_eigen| / max |y_eigen|
  long allocs[kCols] = {};
};

std::vector<int> parse_list(const std::string& s) {
  std::vector<int> v;
  std::size_t p = 0;
  while (p < s.size()) {
    const std::size_t q = s.find(',', p);
    v.push_back(std::stoi(s.substr(p, q == std::string::npos ? std::string::npos : q - p)));
    if (q == std::string::npos) break;
    p = q + 1;
  }
  return v;
}

double rel_err(const std::vector<float>& a, const std::vector<float>& ref) {
  double d = 0, m = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    d = std::max(d, std::fabs(static_cast<double>(a[i]) - static_cast<double>(ref[i])));
    m = std::max(m, std::fabs(static_cast<double>(ref[i])));
  }
  // An all-zero reference (every output cut by the ReLU) would compare nothing: flag it.
  return m > 0 ? d / m : std::nan("");
}

std::int64_t bit_differences(const std::vector<float>& a, const std::vector<float>& b) {
  std::int64_t n = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    n += std::memcmp(&a[i], &b[i], sizeof(float)) != 0 ? 1 : 0;
  return n;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  o.weights = std::string(DSLO_SOURCE_DIR) + "/tests/data/golden_full_weights.safetensors";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument(a + ": missing value");
      return argv[++i];
    };
    if (a == "--threads")
      o.threads = parse_list(next());
    else if (a == "--reps")
      o.reps = std::stoi(next());
    else if (a == "--warmup")
      o.warmup = std::stoi(next());
    else if (a == "--weights")
      o.weights = next();
    else if (a == "--top")
      o.top = std::stoi(next());
    else if (a == "--no-whole")
      o.whole = false;
    else if (a == "--bf16")
      o.bf16 = true;
    else {
      std::fprintf(stderr,
                   "usage: dslo_gemm_libs [--threads 1,2] [--reps 15] [--warmup 3] [--weights F]"
                   " [--top 15] [--no-whole] [--bf16]\n");
      return a == "--help" ? 0 : 2;
    }
  }
  omp_set_num_threads(1);
#if defined(DSLO_HAVE_XSMM)
  libxsmm_init();
#endif

  const auto model = dslo::Model::load(o.weights);
  const std::vector<Gemm> gemms = dslo::bench::frame_gemms(model->config(), dslo::OdometryOptions{},
                                                           dslo::bench::FrameKind::kSteady);
  // Distinct shapes, as GemmTimer keys them.
  using Key = std::tuple<std::int64_t, int, int, int, int, bool, bool>;
  std::map<Key, Distinct> shapes;
  double frame_flops = 0;
  for (const Gemm& g : gemms) {
    const Key key{g.rows, g.in, g.out, g.block_rows, g.layer_in, g.parallel, g.accumulate};
    Distinct& d = shapes[key];
    if (d.count == 0) {
      d.g = g;
      d.flops_each = g.flops();
    }
    ++d.count;
    frame_flops += g.flops();
  }
  std::printf("dslo_gemm_libs: %zu products, %zu distinct shapes, %.4f GFLOP a frame; N = %d\n",
              gemms.size(), shapes.size(), frame_flops * 1e-9, model->config().num_points);
  std::printf("reps %d, warm-up %d; threads", o.reps, o.warmup);
  for (int t : o.threads) std::printf(" %d", t);
  std::printf("; OMP_WAIT_POLICY=%s\n", std::getenv("OMP_WAIT_POLICY") != nullptr
                                            ? std::getenv("OMP_WAIT_POLICY")
                                            : "(unset)");
#if defined(DSLO_HAVE_DNNL)
  {
    const dnnl_version_t* v = dnnl_version();
    std::printf("oneDNN %d.%d.%d (cpu runtime %s), max ISA %s\n", v->major, v->minor, v->patch,
                v->cpu_runtime == DNNL_RUNTIME_OMP ? "OpenMP" : "other",
                std::getenv("DNNL_MAX_CPU_ISA") != nullptr ? std::getenv("DNNL_MAX_CPU_ISA")
                                                           : "(default: the CPU's best)");
  }
#endif
#if defined(DSLO_HAVE_XSMM)
  std::printf("libxsmm %s, target arch %s\n", LIBXSMM_CONFIG_VERSION, libxsmm_get_target_arch());
#endif
  std::fflush(stdout);

  std::vector<Row> rows;
  std::int64_t dnnl_thread_diff = 0, eigen_thread_diff = 0, xsmm_thread_diff = 0,
               dnnl_threads_blocked_diff = 0;
  long dnnl_libsp_allocs = 0, calls = 0;
  std::int64_t whole_thread_diff = 0;
  std::size_t max_scratchpad = 0;
  std::map<std::string, int> impls;
  // (Read only where oneDNN is built in.)
  (void)dnnl_thread_diff;
  (void)dnnl_libsp_allocs;
  (void)max_scratchpad;
  const auto t_start = Clock::now();
  for (auto& [key, d] : shapes) {
    ShapeBench sb(d.g, o);
    calls += static_cast<long>(sb.blocks()) * d.count;
    std::vector<float> y_first[kCols];  // column outputs at the first thread count
    for (std::size_t ti = 0; ti < o.threads.size(); ++ti) {
      const int threads = o.threads[ti];
      sb.set_threads(threads);
      Row row;
      row.d = d;
      row.threads = threads;
      std::vector<Col> cols;
      for (int c = 0; c < kCols; ++c)
        if (sb.has(static_cast<Col>(c))) {
          cols.push_back(static_cast<Col>(c));
          row.has[c] = true;
        }
      // Check: one run from zero, each column against Eigen.
      for (Col c : cols) {
        sb.reset(c);
        sb.run(c);
      }
      for (Col c : cols)
        if (c != kEigenGemm) row.err[c] = rel_err(sb.y(c), sb.y(kEigen));
      if (ti == 0) {
        for (Col c : cols) y_first[c] = sb.y(c);
      } else {
        eigen_thread_diff += bit_differences(sb.y(kEigen), y_first[kEigen]);
        if (row.has[kDnnl])
          dnnl_threads_blocked_diff += bit_differences(sb.y(kDnnl), y_first[kDnnl]);
        if (row.has[kXsmm]) xsmm_thread_diff += bit_differences(sb.y(kXsmm), y_first[kXsmm]);
        if (row.has[kDnnlWhole])
          whole_thread_diff += bit_differences(sb.y(kDnnlWhole), y_first[kDnnlWhole]);
      }
      for (int w = 0; w < o.warmup; ++w)
        for (Col c : cols) sb.run(c);
      // Allocations of one run of each column (after the warm-up).
      for (Col c : cols) {
        if (d.g.accumulate) sb.reset(c);
        dslo::test::start_counting_allocations();
        sb.run(c);
        row.allocs[c] = dslo::test::stop_counting_allocations();
      }
      std::vector<double> times[kCols];
      for (int r = 0; r < o.reps; ++r)
        for (std::size_t j = 0; j < cols.size(); ++j) {
          const Col c = cols[(j + static_cast<std::size_t>(r)) % cols.size()];
          if (d.g.accumulate) sb.reset(c);
          const auto t0 = Clock::now();
          sb.run(c);
          times[c].push_back(ms_since(t0));
        }
      for (Col c : cols) row.ms[c] = dslo::tools::quantile(times[c], 0.5);
      // = products: the output after all the runs is still one product's (no stray beta).
      if (!d.g.accumulate)
        for (Col c : cols)
          if (c != kEigenGemm) row.err[c] = std::max(row.err[c], rel_err(sb.y(c), sb.y(kEigen)));
      rows.push_back(row);
    }
#if defined(DSLO_HAVE_DNNL)
    dnnl_thread_diff += sb.dnnl_thread_dependence();
    dnnl_libsp_allocs += sb.dnnl_library_scratchpad_allocations() * d.count;
    max_scratchpad = std::max(max_scratchpad, sb.dnnl_scratchpad_bytes());
    impls[sb.dnnl_impl()] += d.count;
#endif
    if (!sb.notes().empty())
      std::printf("note (%lld x %d -> %d):%s\n", static_cast<long long>(d.g.rows), d.g.in, d.g.out,
                  sb.notes().c_str());
  }
  std::printf(
      "timing took %.1f s; %ld product calls a frame in the engine's blocking (%zu "
      "products)\n\n",
      ms_since(t_start) * 1e-3, calls, gemms.size());

  // Tables: per thread count, shapes by Eigen's share of the frame, then the totals.
  for (int threads : o.threads) {
    std::vector<const Row*> rs;
    for (const Row& r : rows)
      if (r.threads == threads) rs.push_back(&r);
    std::sort(rs.begin(), rs.end(), [](const Row* a, const Row* b) {
      return a->ms[kEigen] * a->d.count > b->ms[kEigen] * b->d.count;
    });
    bool has[kCols] = {};
    for (const Row* r : rs)
      for (int c = 0; c < kCols; ++c) has[c] = has[c] || r->has[c];
    std::printf(
        "== %d thread%s: per shape (sorted by Eigen's frame share), ms = median of one "
        "product, GF = GFLOP/s ==\n",
        threads, threads == 1 ? "" : "s");
    std::printf("%7s %4s %4s %5s %3s %2s %3s", "rows", "in", "out", "block", "par", "+=", "n");
    for (int c = 0; c < kCols; ++c)
      if (has[c]) std::printf(" | %10s ms    GF", kColName[c]);
    std::printf(" | rel.err dnnl/xsmm\n");
    double sum[kCols] = {};
    long allocs[kCols] = {};
    double max_err[kCols] = {};
    int shown = 0;
    for (const Row* r : rs) {
      for (int c = 0; c < kCols; ++c)
        if (r->has[c]) {
          sum[c] += r->ms[c] * r->d.count;
          allocs[c] += r->allocs[c] * r->d.count;
          max_err[c] = std::max(max_err[c], r->err[c]);
        }
      if (o.top > 0 && shown >= o.top) continue;
      ++shown;
      const Gemm& g = r->d.g;
      std::printf("%7lld %4d %4d %5d %3s %2s %3d", static_cast<long long>(g.rows), g.in, g.out,
                  g.block_rows, g.parallel ? "yes" : "no", g.accumulate ? "+=" : "=", r->d.count);
      for (int c = 0; c < kCols; ++c)
        if (has[c]) {
          if (r->has[c])
            std::printf(" | %13.4f %5.0f", r->ms[c], r->d.flops_each / (r->ms[c] * 1e6));
          else
            std::printf(" | %19s", "-");
        }
      std::printf(" | %.1e / %.1e\n", r->err[kDnnl], r->err[kXsmm]);
    }
    if (o.top > 0 && static_cast<int>(rs.size()) > o.top)
      std::printf("  (%zu more shapes in the sums)\n", rs.size() - static_cast<std::size_t>(o.top));
    std::printf("frame sum (%d thread%s, %.4f GFLOP):", threads, threads == 1 ? "" : "s",
                frame_flops * 1e-9);
    for (int c = 0; c < kCols; ++c)
      if (has[c])
        std::printf("  %s %.2f ms (%.0f GFLOP/s, %.3fx eigen)", kColName[c], sum[c],
                    frame_flops / (sum[c] * 1e6), sum[c] / sum[kEigen]);
    std::printf("\nheap allocations a frame:");
    for (int c = 0; c < kCols; ++c)
      if (has[c]) std::printf("  %s %ld", kColName[c], allocs[c]);
    std::printf("\nmax rel. error against eigen:");
    for (int c = 0; c < kCols; ++c)
      if (has[c]) std::printf("  %s %.2e", kColName[c], max_err[c]);
    std::printf("\n\n");
  }
  std::printf("determinism (floats that differ bit for bit over all shapes):\n");
  std::printf("  eigen, blocked, %d vs %d threads: %lld\n", o.threads.front(), o.threads.back(),
              static_cast<long long>(eigen_thread_diff));
#if defined(DSLO_HAVE_DNNL)
  std::printf("  dnnl, blocked (1-thread primitives), %d vs %d threads: %lld\n", o.threads.front(),
              o.threads.back(), static_cast<long long>(dnnl_threads_blocked_diff));
  std::printf(
      "  dnnl, each block by a primitive created and run with omp max threads 2, against "
      "1: %lld\n",
      static_cast<long long>(dnnl_thread_diff));
  std::printf("  dnnl-whole (oneDNN's own threads over all rows), %d vs %d threads: %lld\n",
              o.threads.front(), o.threads.back(), static_cast<long long>(whole_thread_diff));
  std::printf(
      "oneDNN: user scratchpad, largest %zu bytes; allocations of one frame's blocked "
      "products with the library's scratchpad (default mode): %ld\n",
      max_scratchpad, dnnl_libsp_allocs);
  std::printf("oneDNN implementations (products):");
  for (const auto& [name, n] : impls) std::printf("  %s %d", name.c_str(), n);
  std::printf("\n");
#endif
#if defined(DSLO_HAVE_XSMM)
  std::printf("  xsmm, blocked, %d vs %d threads: %lld\n", o.threads.front(), o.threads.back(),
              static_cast<long long>(xsmm_thread_diff));
  libxsmm_finalize();
#endif
  return 0;
}
