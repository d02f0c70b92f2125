#include "kernels/batchnorm.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "kernels/parallel.hpp"
#include "kernels/types.hpp"

namespace dslo::kernels {
namespace {

void check(int m, int c) {
  if (m < 1 || c < 1)
    throw std::invalid_argument("batchnorm_relu: need m >= 1 rows, c >= 1 channels");
}

int blocks_of(int m) { return (m + kBatchNormBlockRows - 1) / kBatchNormBlockRows; }

/// row(r) for every row, parallel over the fixed blocks (an element-wise pass).
template <typename Row>
void each_row(int m, int num_threads, Row&& row) {
  parallel_for(blocks_of(m), num_threads, [&](int b, int) {
    const int end = std::min(m, (b + 1) * kBatchNormBlockRows);
    for (int r = b * kBatchNormBlockRows; r < end; ++r) row(r);
  });
}

/// The caller's scratch: two double totals of c, four float coefficient rows of c, then 2c float
/// partial sums a block.
struct Scratch {
  double* total_a;
  double* total_b;
  float* coeff;   // 4c
  float* blocks;  // blocks * 2c
};

Scratch split(float* scratch, int c) {
  auto* totals = reinterpret_cast<double*>(scratch);
  float* coeff = scratch + 4 * sz(c);
  return {totals, totals + c, coeff, coeff + 4 * sz(c)};
}

/// Per block b of kBatchNormBlockRows rows, float partial sums a[ch], s[ch] from
/// `row_terms(row, a, s)` (vectorisable; a block's float sum errs by ~1e-6 relative), then the
/// blocks added in double in block order: independent of the thread count.
template <typename RowTerms>
void block_sums(const Scratch& w, int m, int c, int num_threads, RowTerms&& row_terms) {
  const int blocks = blocks_of(m);
  parallel_for(blocks, num_threads, [&](int b, int) {
    float* a = w.blocks + static_cast<std::ptrdiff_t>(b) * 2 * c;
    float* s = a + c;
    std::fill(a, a + 2 * c, 0.f);
    const int end = std::min(m, (b + 1) * kBatchNormBlockRows);
    for (int r = b * kBatchNormBlockRows; r < end; ++r) row_terms(r, a, s);
  });
  std::fill(w.total_a, w.total_a + c, 0.0);
  std::fill(w.total_b, w.total_b + c, 0.0);
  for (int b = 0; b < blocks; ++b) {
    const float* a = w.blocks + static_cast<std::ptrdiff_t>(b) * 2 * c;
    for (int ch = 0; ch < c; ++ch) {
      w.total_a[ch] += static_cast<double>(a[ch]);
      w.total_b[ch] += static_cast<double>(a[c + ch]);
    }
  }
}

}  // namespace

std::size_t batchnorm_scratch_floats(int m, int c) {
  const std::size_t cc = sz(std::max(c, 1));
  return 4 * cc + 4 * cc + sz(blocks_of(std::max(m, 1))) * 2 * cc;
}

namespace {

void batchnorm_statistics(float* mean, float* var, float* invstd, const float* x,
                          const float* weight, const float* bias, int m, int c, float eps,
                          const Scratch& w, int num_threads) {
  const std::ptrdiff_t ld = c;
  // One pass for both moments, of d = x - K with K the first row: K is a sample of the channel,
  // so E[d]^2 is of the order of the variance and E[d^2] - E[d]^2 does not cancel badly.
  float* __restrict K = w.coeff + 2 * c;
  std::copy(x, x + c, K);
  block_sums(w, m, c, num_threads, [&](int r, float* __restrict a, float* __restrict s) {
    const float* __restrict row = x + r * ld;
    for (int ch = 0; ch < c; ++ch) {
      const float d = row[ch] - K[ch];
      a[ch] += d;
      s[ch] += d * d;
    }
  });
  float* __restrict scale = w.coeff;
  float* __restrict shift = scale + c;
  for (int ch = 0; ch < c; ++ch) {
    const double mean_d = w.total_a[ch] / m;
    const double v = std::max(0.0, w.total_b[ch] / m - mean_d * mean_d);
    mean[ch] = static_cast<float>(static_cast<double>(K[ch]) + mean_d);
    var[ch] = static_cast<float>(v);
    invstd[ch] = static_cast<float>(1.0 / std::sqrt(v + static_cast<double>(eps)));
    scale[ch] = invstd[ch] * weight[ch];
    shift[ch] = bias[ch] - mean[ch] * scale[ch];
  }
}

/// The forward's scale and shift (scratch's first two coefficient rows) from its outputs, so
/// that a backward recomputes the ReLU's mask (x * scale + shift > 0) from x instead of reading
/// y: one tensor less in its passes.
void scale_shift(const Scratch& w, const float* mean, const float* invstd, const float* weight,
                 const float* bias, int c) {
  float* __restrict scale = w.coeff;
  float* __restrict shift = scale + c;
  for (int ch = 0; ch < c; ++ch) {
    scale[ch] = invstd[ch] * weight[ch];
    shift[ch] = bias[ch] - mean[ch] * scale[ch];
  }
}

/// One group of batchnorm_relu_max_forward: the running maximum of y over its k rows `in`
/// (k, c) and the first row that reached it (strict >). Channels in chunks of kMaxLanes, the
/// rows inner, so a chunk's maxima and rows stay in registers. (A function of its own: inside the
/// caller's lambda GCC had to assume the int32 stores could change the captured c and k, and
/// did not vectorise: 4 ms against 0.6 for batchnorm_relu_forward's pass over the same
/// (2048 * 8, 64) rows.)
constexpr int kMaxLanes = 16;

/// Channels [0, lanes) of a group; lanes == kMaxLanes is the fast case (fixed width: the
/// compiler keeps the chunk in vector registers), fewer the tail of c.
template <bool Full>
void max_chunk(float* __restrict best, Index* __restrict at, const float* __restrict in,
               const float* __restrict scale, const float* __restrict shift, int k, int c,
               int lanes) {
  const int n = Full ? kMaxLanes : lanes;
  float b[kMaxLanes];
  Index a[kMaxLanes];
  for (int l = 0; l < n; ++l) {
    b[l] = std::max(0.f, in[l] * scale[l] + shift[l]);
    a[l] = 0;
  }
  for (int j = 1; j < k; ++j) {
    const float* __restrict row = in + static_cast<std::ptrdiff_t>(j) * c;
    for (int l = 0; l < n; ++l) {
      const float y = std::max(0.f, row[l] * scale[l] + shift[l]);
      const bool gt = y > b[l];
      b[l] = gt ? y : b[l];
      a[l] = gt ? j : a[l];
    }
  }
  for (int l = 0; l < n; ++l) {
    best[l] = b[l];
    at[l] = a[l];
  }
}

void max_group(float* __restrict best, Index* __restrict at, const float* __restrict in,
               const float* __restrict scale, const float* __restrict shift, int k, int c) {
  int ch = 0;
  for (; ch + kMaxLanes <= c; ch += kMaxLanes)
    max_chunk<true>(best + ch, at + ch, in + ch, scale + ch, shift + ch, k, c, kMaxLanes);
  if (ch < c) max_chunk<false>(best + ch, at + ch, in + ch, scale + ch, shift + ch, k, c, c - ch);
}

/// dx of one group of batchnorm_relu_max_backward (k rows of c): the chosen row's gradient where
/// its y > 0, then the BatchNorm terms (a function of its own for the same reason as max_group).
void max_group_backward(float* __restrict dx, const float* __restrict d, const Index* __restrict at,
                        const float* __restrict in, const float* __restrict scale,
                        const float* __restrict shift, const float* __restrict mu,
                        const float* __restrict is, const float* __restrict weight,
                        const float* __restrict g_mean, const float* __restrict xhat_coeff, int k,
                        int c) {
  for (int j = 0; j < k; ++j) {
    const float* __restrict row = in + static_cast<std::ptrdiff_t>(j) * c;
    float* __restrict o = dx + static_cast<std::ptrdiff_t>(j) * c;
    for (int ch = 0; ch < c; ++ch) {
      const bool chosen = at[ch] == j && row[ch] * scale[ch] + shift[ch] > 0.f;
      const float gi = chosen ? d[ch] : 0.f;
      const float xhat = (row[ch] - mu[ch]) * is[ch];
      o[ch] = (weight[ch] * is[ch]) * (gi - g_mean[ch] - xhat * xhat_coeff[ch]);
    }
  }
}

/// From the backward's sums over m rows (totals a: of g, b: of g * xhat): dbias, dweight, and in
/// scratch's coefficient rows 2 and 3 the per-channel terms of dx = k * (g - dbias / m - xhat *
/// dweight / m), k = weight * invstd.
void gradient_coefficients(const Scratch& w, float* dweight, float* dbias, int m, int c) {
  float* __restrict g_mean = w.coeff + 2 * c;
  float* __restrict xhat_coeff = g_mean + c;
  for (int ch = 0; ch < c; ++ch) {
    dbias[ch] = static_cast<float>(w.total_a[ch]);
    dweight[ch] = static_cast<float>(w.total_b[ch]);
    g_mean[ch] = static_cast<float>(w.total_a[ch] / m);
    xhat_coeff[ch] = static_cast<float>(w.total_b[ch] / m);
  }
}

}  // namespace

void batchnorm_relu_forward(float* y, float* mean, float* var, float* invstd, const float* x,
                            const float* weight, const float* bias, int m, int c, float eps,
                            float* scratch, int num_threads) {
  check(m, c);
  const Scratch w = split(scratch, c);
  const std::ptrdiff_t ld = c;
  batchnorm_statistics(mean, var, invstd, x, weight, bias, m, c, eps, w, num_threads);
  const float* __restrict scale = w.coeff;
  const float* __restrict shift = scale + c;
  // Normalise, scale, shift, ReLU, as y = max(0, x * scale + shift) (what the backward's mask
  // recomputes: this file is compiled without FMA contraction, so both round alike).
  each_row(m, num_threads, [&](int r) {
    const float* __restrict in = x + r * ld;
    float* __restrict out = y + r * ld;
    for (int ch = 0; ch < c; ++ch) out[ch] = std::max(0.f, in[ch] * scale[ch] + shift[ch]);
  });
}

void batchnorm_relu_backward(float* dx, float* dweight, float* dbias, const float* dy,
                             const float* x, const float* mean, const float* invstd,
                             const float* weight, const float* bias, int m, int c, float* scratch,
                             int num_threads) {
  check(m, c);
  const Scratch w = split(scratch, c);
  const std::ptrdiff_t ld = c;
  scale_shift(w, mean, invstd, weight, bias, c);
  const float* __restrict scale = w.coeff;
  const float* __restrict shift = scale + c;
  // __restrict: with this many pointers GCC gives up its run-time alias checks and would not
  // vectorise (measured: 4x slower).
  const float* __restrict mu = mean;
  const float* __restrict is = invstd;
  block_sums(w, m, c, num_threads, [&](int r, float* __restrict a, float* __restrict s) {
    const float* __restrict g = dy + r * ld;
    const float* __restrict in = x + r * ld;
    for (int ch = 0; ch < c; ++ch) {
      const float gi = in[ch] * scale[ch] + shift[ch] > 0.f ? g[ch] : 0.f;
      a[ch] += gi;
      s[ch] += gi * ((in[ch] - mu[ch]) * is[ch]);
    }
  });
  const float* __restrict g_mean = w.coeff + 2 * c;
  const float* __restrict xhat_coeff = g_mean + c;
  gradient_coefficients(w, dweight, dbias, m, c);
  each_row(m, num_threads, [&](int r) {
    const float* __restrict g = dy + r * ld;
    const float* __restrict in = x + r * ld;
    float* __restrict o = dx + r * ld;
    for (int ch = 0; ch < c; ++ch) {
      const float gi = in[ch] * scale[ch] + shift[ch] > 0.f ? g[ch] : 0.f;
      const float xhat = (in[ch] - mu[ch]) * is[ch];
      o[ch] = (weight[ch] * is[ch]) * (gi - g_mean[ch] - xhat * xhat_coeff[ch]);
    }
  });
}

void batchnorm_relu_max_forward(float* out, Index* arg, float* mean, float* var, float* invstd,
                                const float* x, const float* weight, const float* bias, int groups,
                                int k, int c, float eps, float* scratch, int num_threads) {
  check(groups, c);
  if (k < 1) throw std::invalid_argument("batchnorm_relu_max: need k >= 1 rows a group");
  const Scratch w = split(scratch, c);
  const std::ptrdiff_t ld = c;
  batchnorm_statistics(mean, var, invstd, x, weight, bias, groups * k, c, eps, w, num_threads);
  const float* __restrict scale = w.coeff;
  const float* __restrict shift = scale + c;
  // Per group: the running maximum of y over its k rows and the first row that reached it
  // (strict >), channel by channel in one vectorisable pass over the rows.
  each_row(groups, num_threads, [&](int g) {
    max_group(out + g * ld, arg + g * ld, x + static_cast<std::ptrdiff_t>(g) * k * ld, scale, shift,
              k, c);
  });
}

void batchnorm_relu_max_backward(float* dx, float* dweight, float* dbias, const float* dout,
                                 const Index* arg, const float* x, const float* mean,
                                 const float* invstd, const float* weight, const float* bias,
                                 int groups, int k, int c, float* scratch, int num_threads) {
  check(groups, c);
  if (k < 1) throw std::invalid_argument("batchnorm_relu_max: need k >= 1 rows a group");
  const Scratch w = split(scratch, c);
  const std::ptrdiff_t ld = c;
  const int m = groups * k;
  scale_shift(w, mean, invstd, weight, bias, c);
  const float* __restrict scale = w.coeff;
  const float* __restrict shift = scale + c;
  const float* __restrict mu = mean;
  const float* __restrict is = invstd;
  // The sums over the chosen rows, a group's terms in one block row (fixed blocks of groups).
  block_sums(w, groups, c, num_threads, [&](int g, float* __restrict a, float* __restrict s) {
    const float* __restrict in = x + static_cast<std::ptrdiff_t>(g) * k * ld;
    const float* __restrict d = dout + g * ld;
    const Index* __restrict at = arg + g * ld;
    for (int ch = 0; ch < c; ++ch) {
      const float xi = in[at[ch] * ld + ch];
      const float gi = xi * scale[ch] + shift[ch] > 0.f ? d[ch] : 0.f;
      a[ch] += gi;
      s[ch] += gi * ((xi - mu[ch]) * is[ch]);
    }
  });
  const float* __restrict g_mean = w.coeff + 2 * c;
  const float* __restrict xhat_coeff = g_mean + c;
  gradient_coefficients(w, dweight, dbias, m, c);
  each_row(groups, num_threads, [&](int g) {
    const std::ptrdiff_t row = static_cast<std::ptrdiff_t>(g) * k * ld;
    max_group_backward(dx + row, dout + g * ld, arg + g * ld, x + row, scale, shift, mu, is, weight,
                       g_mean, xhat_coeff, k, c);
  });
}

void batchnorm_relu_forward_reference(float* y, float* mean, float* var, float* invstd,
                                      const float* x, const float* weight, const float* bias, int m,
                                      int c, float eps) {
  check(m, c);
  auto X = [&](int r, int ch) { return static_cast<double>(x[sz(r) * sz(c) + sz(ch)]); };
  for (int ch = 0; ch < c; ++ch) {
    double s = 0.0;
    for (int r = 0; r < m; ++r) s += X(r, ch);
    const double mu = s / m;
    double v = 0.0;
    for (int r = 0; r < m; ++r) v += (X(r, ch) - mu) * (X(r, ch) - mu);
    v /= m;
    const double is = 1.0 / std::sqrt(v + static_cast<double>(eps));
    mean[ch] = static_cast<float>(mu);
    var[ch] = static_cast<float>(v);
    invstd[ch] = static_cast<float>(is);
    const double w = weight[ch], b = bias[ch];
    for (int r = 0; r < m; ++r)
      y[sz(r) * sz(c) + sz(ch)] = static_cast<float>(std::max(0.0, (X(r, ch) - mu) * is * w + b));
  }
}

void batchnorm_relu_backward_reference(float* dx, float* dweight, float* dbias, const float* dy,
                                       const float* x, const float* y, const float* mean,
                                       const float* invstd, const float* weight, int m, int c) {
  check(m, c);
  auto at = [&](int r, int ch) { return sz(r) * sz(c) + sz(ch); };
  for (int ch = 0; ch < c; ++ch) {
    const double mu = mean[ch], is = invstd[ch], w = weight[ch];
    // The ReLU passes the gradient where the forward's output is positive.
    auto g = [&](int r) { return y[at(r, ch)] > 0.f ? static_cast<double>(dy[at(r, ch)]) : 0.0; };
    auto xhat = [&](int r) { return (static_cast<double>(x[at(r, ch)]) - mu) * is; };
    double sg = 0.0, sgx = 0.0;
    for (int r = 0; r < m; ++r) {
      sg += g(r);
      sgx += g(r) * xhat(r);
    }
    dbias[ch] = static_cast<float>(sg);
    dweight[ch] = static_cast<float>(sgx);
    for (int r = 0; r < m; ++r)
      dx[at(r, ch)] = static_cast<float>(w * is * (g(r) - sg / m - xhat(r) * sgx / m));
  }
}

}  // namespace dslo::kernels
