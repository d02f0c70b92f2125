#include "kernels/dense.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Core>
#include <stdexcept>
#include <string>

#include "kernels/fast_exp.hpp"
#include "kernels/parallel.hpp"

#if defined(DSLO_HAVE_LIBXSMM)
#include <libxsmm.h>
#endif

namespace dslo::kernels {
namespace {

using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Stride = Eigen::OuterStride<>;
using MapY = Eigen::Map<RowMajor, Eigen::Unaligned, Stride>;
using MapX = Eigen::Map<const RowMajor, Eigen::Unaligned, Stride>;

inline float activated(float v, Activation act) {
  switch (act) {
    case Activation::kRelu:
      return std::max(v, 0.f);
    case Activation::kSigmoid:
      return sigmoid_fast(v);
    case Activation::kTanh:
      return tanh_fast(v);
    case Activation::kNone:
      break;
  }
  return v;
}

// The Eigen product of one chunk of rows: rows * in and out * in within kMaxProductFloats.
void eigen_product(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
                   bool accumulate) {
  MapY Y(y, rows, w.out, Stride(ld_y));
  const MapX X(x, rows, w.in, Stride(ld_x));
  const MapX W(w.weight, w.out, w.in, Stride(w.stride()));
  if (accumulate)
    Y.noalias() += X * W.transpose();
  else
    Y.noalias() = X * W.transpose();
}

#if defined(DSLO_HAVE_LIBXSMM)
// libxsmm's registry and code cache, set up once when the library is loaded (never in a frame).
struct XsmmInit {
  XsmmInit() { libxsmm_init(); }
};
const XsmmInit g_xsmm_init;

// Row-major y (rows, out) [+]= x (rows, in) W^T is, column-major, Y^T (out x rows, ld_y) [+]=
// A (out x in, lda out) X^T (in x rows, ld_x), where A column-major is W^T row-major: weight_t.
// libxsmm 1.17 has no JIT kernel for a transposed A, hence the bound copy. The kernel for the
// call's (m, n, k, lda, ldb, ldc, beta) is generated on its first use (code pages mmap'd, no
// heap) and found in libxsmm's thread-safe registry afterwards, without allocating. Returns
// false where libxsmm declines the shape (then the caller runs Eigen's product).
bool xsmm_product(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
                  bool accumulate) {
  const libxsmm_blasint lda = w.out, ldb = ld_x, ldc = ld_y;
  const float alpha = 1.f, beta = accumulate ? 1.f : 0.f;
  const int flags = LIBXSMM_GEMM_FLAG_NONE;
  const libxsmm_smmfunction kernel =
      libxsmm_smmdispatch(w.out, rows, w.in, &lda, &ldb, &ldc, &alpha, &beta, &flags, nullptr);
  if (kernel == nullptr) return false;
  kernel(w.weight_t, x, y);
  return true;
}
#endif

// The one matrix product of the library: y (rows, ld_y) [+]= x (rows, ld_x) W^T. libxsmm for a
// Dense with weight_t in a libxsmm build (all rows in one call), else Eigen's product over
// chunks of rows that keep each operand within kMaxProductFloats (see dense.hpp).
void product(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
             bool accumulate) {
  if (static_cast<long long>(w.out) * w.in > kMaxProductFloats)
    throw std::invalid_argument("dslo::kernels::linear: a " + std::to_string(w.out) + " x " +
                                std::to_string(w.in) + " weight exceeds kMaxProductFloats");
#if defined(DSLO_HAVE_LIBXSMM)
  if (w.weight_t != nullptr && xsmm_product(y, ld_y, x, ld_x, rows, w, accumulate)) return;
#endif
  const int chunk = std::max(1, kMaxProductFloats / std::max(1, w.in));
  for (int r0 = 0; r0 < rows; r0 += chunk)
    eigen_product(y + sz(r0) * sz(ld_y), ld_y, x + sz(r0) * sz(ld_x), ld_x,
                  std::min(chunk, rows - r0), w, accumulate);
}

}  // namespace

const char* product_library() { return product_uses_weight_t() ? "libxsmm" : "eigen"; }

bool product_uses_weight_t() {
#if defined(DSLO_HAVE_LIBXSMM)
  return true;
#else
  return false;
#endif
}

int Mlp::max_width() const {
  int w = 0;
  for (int i = 0; i < depth; ++i) w = std::max(w, layer[i].out);
  return w;
}

void linear(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
            bool accumulate) {
  if (rows <= 0) return;
  product(y, ld_y, x, ld_x, rows, w, accumulate);
  if (w.bias != nullptr)
    for (int r = 0; r < rows; ++r) {
      float* row = y + sz(r) * sz(ld_y);
      for (int c = 0; c < w.out; ++c) row[c] += w.bias[c];
    }
}

void activate(float* y, int ld_y, int rows, int cols, Activation act) {
  if (act == Activation::kNone) return;
  for (int r = 0; r < rows; ++r) {
    float* row = y + sz(r) * sz(ld_y);
    switch (act) {
      case Activation::kRelu:
        for (int c = 0; c < cols; ++c) row[c] = std::max(row[c], 0.f);
        break;
      case Activation::kSigmoid:
        for (int c = 0; c < cols; ++c) row[c] = sigmoid_fast(row[c]);
        break;
      case Activation::kTanh:
        for (int c = 0; c < cols; ++c) row[c] = tanh_fast(row[c]);
        break;
      case Activation::kNone:
        break;
    }
  }
}

void dense(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w, Activation act) {
  if (act != Activation::kRelu || w.bias == nullptr) {
    linear(y, ld_y, x, ld_x, rows, w, false);
    activate(y, ld_y, rows, w.out, act);
    return;
  }
  // The common case (an MLP layer): one pass over the output for bias and ReLU together.
  if (rows <= 0) return;
  product(y, ld_y, x, ld_x, rows, w, false);
  for (int r = 0; r < rows; ++r) {
    float* row = y + sz(r) * sz(ld_y);
    for (int c = 0; c < w.out; ++c) row[c] = std::max(row[c] + w.bias[c], 0.f);
  }
}

std::size_t mlp_scratch_floats(const Mlp& m, int rows) {
  return m.depth <= 1
             ? 0
             : 2 * static_cast<std::size_t>(rows) * static_cast<std::size_t>(m.max_width());
}

void mlp(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m, Activation act,
         float* scratch) {
  const int width = m.max_width();
  float* ping = scratch;
  float* pong = scratch + sz(rows) * sz(width);
  const float* in = x;
  int ld_in = ld_x;
  for (int i = 0; i < m.depth; ++i) {
    const bool last = i + 1 == m.depth;
    float* out = last ? y : (i % 2 == 0 ? ping : pong);
    const int ld_out = last ? ld_y : width;
    dense(out, ld_out, in, ld_in, rows, m.layer[i], act);
    in = out;
    ld_in = ld_out;
  }
}

void dense_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
                    Activation act, bool accumulate, Team& team) {
  team.for_each((rows + kRowBlock - 1) / kRowBlock, [&](int b) {
    const int r0 = b * kRowBlock, n = std::min(kRowBlock, rows - r0);
    float* yb = y + sz(r0) * sz(ld_y);
    linear(yb, ld_y, x + sz(r0) * sz(ld_x), ld_x, n, w, accumulate);
    activate(yb, ld_y, n, w.out, act);
  });
}

void dense_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
                    Activation act, bool accumulate, int num_threads) {
  parallel_region(rows > kRowBlock ? num_threads : 1, [&](Team& team) {
    dense_parallel(y, ld_y, x, ld_x, rows, w, act, accumulate, team);
  });
}

std::size_t mlp_parallel_scratch_floats(const Mlp& m, int num_threads) {
  return sz(resolve_threads(num_threads)) * mlp_scratch_floats(m, kRowBlock);
}

void mlp_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m,
                  Activation act, float* scratch, Team& team) {
  const std::size_t per_thread = mlp_scratch_floats(m, kRowBlock);
  team.for_each((rows + kRowBlock - 1) / kRowBlock, [&](int b) {
    const int r0 = b * kRowBlock, n = std::min(kRowBlock, rows - r0);
    mlp(y + sz(r0) * sz(ld_y), ld_y, x + sz(r0) * sz(ld_x), ld_x, n, m, act,
        scratch + per_thread * sz(team.rank()));
  });
}

void mlp_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m,
                  Activation act, float* scratch, int num_threads) {
  parallel_region(rows > kRowBlock ? num_threads : 1,
                  [&](Team& team) { mlp_parallel(y, ld_y, x, ld_x, rows, m, act, scratch, team); });
}

namespace {

// Rows per libxsmm call within a chunk (K of the JIT kernel): 64-512 ran alike on a Zen 5 core.
constexpr int kGradientBlockRows = 256;

// out x in of a chunk of n rows: p [=] dy^T x (accumulate: +=).
void weight_gradient_chunk(float* p, const float* dy, const float* x, int n, int out, int in) {
#if defined(DSLO_HAVE_LIBXSMM)
  // Row-major dw (out, in) is, column-major, C (in x out, ldc in) = A (in x n, lda in: x's rows
  // as columns) B^T, where B (out x n, ldb out) column-major is dy's rows as columns: the JIT
  // kernel reads B transposed (TRANS_B), so neither operand is copied.
  bool done = true;
  for (int r0 = 0; r0 < n; r0 += kGradientBlockRows) {
    const int k = std::min(kGradientBlockRows, n - r0);
    const libxsmm_blasint lda = in, ldb = out, ldc = in;
    const float alpha = 1.f, beta = r0 == 0 ? 0.f : 1.f;
    const int flags = LIBXSMM_GEMM_FLAG_TRANS_B;
    const libxsmm_smmfunction kernel =
        libxsmm_smmdispatch(in, out, k, &lda, &ldb, &ldc, &alpha, &beta, &flags, nullptr);
    if (kernel == nullptr) {
      done = false;  // libxsmm declined a block's shape: Eigen's product for the whole chunk
      break;
    }
    kernel(x + sz(r0) * sz(in), dy + sz(r0) * sz(out), p);
  }
  if (done) return;
#endif
  using Map = Eigen::Map<const RowMajor>;
  Eigen::Map<RowMajor> P(p, out, in);
  P.noalias() = Map(dy, n, out).transpose() * Map(x, n, in);
}

int gradient_chunks(int rows) { return (rows + kGradientChunkRows - 1) / kGradientChunkRows; }

}  // namespace

std::size_t linear_weight_gradient_scratch_floats(int rows, int out, int in) {
  return sz(std::max(0, gradient_chunks(std::max(rows, 1)) - 1)) * sz(std::max(out, 0)) *
         sz(std::max(in, 0));
}

void linear_weight_gradient(float* dw, const float* dy, const float* x, int rows, int out, int in,
                            float* scratch, int num_threads) {
  if (rows < 1 || out < 1 || in < 1)
    throw std::invalid_argument("dslo::kernels::linear_weight_gradient: need rows, out, in >= 1");
  const int chunks = gradient_chunks(rows);
  const std::size_t size = sz(out) * sz(in);
  parallel_for(chunks, num_threads, [&](int c, int) {
    const int r0 = c * kGradientChunkRows, n = std::min(kGradientChunkRows, rows - r0);
    float* p = c == 0 ? dw : scratch + sz(c - 1) * size;
    weight_gradient_chunk(p, dy + sz(r0) * sz(out), x + sz(r0) * sz(in), n, out, in);
  });
  for (int c = 1; c < chunks; ++c) {
    const float* __restrict p = scratch + sz(c - 1) * size;
    float* __restrict d = dw;
    for (std::size_t e = 0; e < size; ++e) d[e] += p[e];
  }
}

void linear_weight_gradient_reference(float* dw, const float* dy, const float* x, int rows,
                                      int out, int in) {
  for (int o = 0; o < out; ++o)
    for (int i = 0; i < in; ++i) {
      double acc = 0.0;
      for (int r = 0; r < rows; ++r)
        acc += static_cast<double>(dy[sz(r) * sz(out) + sz(o)]) *
               static_cast<double>(x[sz(r) * sz(in) + sz(i)]);
      dw[sz(o) * sz(in) + sz(i)] = static_cast<float>(acc);
    }
}

void dense_reference(float* y, const float* x, int ld_x, int rows, const Dense& w, Activation act) {
  for (int r = 0; r < rows; ++r)
    for (int o = 0; o < w.out; ++o) {
      double acc = w.bias != nullptr ? static_cast<double>(w.bias[o]) : 0.0;
      for (int i = 0; i < w.in; ++i)
        acc += static_cast<double>(w.weight[sz(o) * sz(w.stride()) + sz(i)]) *
               static_cast<double>(x[sz(r) * sz(ld_x) + sz(i)]);
      y[sz(r) * sz(w.out) + sz(o)] = activated(static_cast<float>(acc), act);
    }
}

}  // namespace dslo::kernels
