// Reductions over neighbours and points. Each output row is computed by one thread, in a fixed
// order (j ascending), with per-channel stack buffers processed in channel chunks.
#include "kernels/reduce.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace dslo::kernels {
namespace {

constexpr int kChannelChunk = 256;  // per-channel scratch on the stack, any C in chunks

// out[c0, c1) for one query row: softmax over the k rows of `logit(j)` weighting `value(j)`.
template <typename LogitRow, typename ValueRow>
void softmax_row(float* out, int k, int c0, int c1, LogitRow logit, ValueRow value) {
  float mx[kChannelChunk];
  float sum[kChannelChunk];
  const int w = c1 - c0;
  std::fill(mx, mx + w, -std::numeric_limits<float>::infinity());
  std::fill(sum, sum + w, 0.f);
  for (int j = 0; j < k; ++j) {
    const float* a = logit(j) + c0;
    for (int c = 0; c < w; ++c) mx[c] = std::max(mx[c], a[c]);
  }
  for (int j = 0; j < k; ++j) {
    const float* a = logit(j) + c0;
    for (int c = 0; c < w; ++c) sum[c] += std::exp(a[c] - mx[c]);
  }
  std::fill(out + c0, out + c1, 0.f);
  for (int j = 0; j < k; ++j) {
    const float* a = logit(j) + c0;
    const float* e = value(j) + c0;
    for (int c = 0; c < w; ++c) out[c0 + c] += (std::exp(a[c] - mx[c]) / sum[c]) * e[c];
  }
}

void check(int m, int k, int C, const char* what) {
  if (m < 0 || k < 1 || C < 0) throw std::invalid_argument(std::string("dslo::kernels::") + what + ": bad sizes");
}

}  // namespace

void max_over_neighbours(float* out, const float* in, int m, int k, int C, int num_threads) {
  check(m, k, C, "max_over_neighbours");
  const auto uC = static_cast<std::size_t>(C);
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int i = 0; i < m; ++i) {
    const float* rows = in + static_cast<std::size_t>(i) * k * uC;
    float* o = out + static_cast<std::size_t>(i) * uC;
    std::copy(rows, rows + uC, o);
    for (int j = 1; j < k; ++j) {
      const float* r = rows + static_cast<std::size_t>(j) * uC;
      for (std::size_t c = 0; c < uC; ++c) o[c] = std::max(o[c], r[c]);
    }
  }
}

void softmax_weighted_sum(float* out, const float* logits, const float* values, int m, int k,
                          int C, int num_threads) {
  check(m, k, C, "softmax_weighted_sum");
  const auto uC = static_cast<std::size_t>(C);
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int i = 0; i < m; ++i) {
    const std::size_t base = static_cast<std::size_t>(i) * k;
    for (int c0 = 0; c0 < C; c0 += kChannelChunk) {
      softmax_row(out + i * uC, k, c0, std::min(C, c0 + kChannelChunk),
                  [&](int j) { return logits + (base + j) * uC; },
                  [&](int j) { return values + (base + j) * uC; });
    }
  }
}

void softmax_weighted_sum_gathered(float* out, const float* logits, const float* values,
                                   const Index* idx, int m, int k, int C, int num_threads) {
  check(m, k, C, "softmax_weighted_sum_gathered");
  const auto uC = static_cast<std::size_t>(C);
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int i = 0; i < m; ++i) {
    const std::size_t base = static_cast<std::size_t>(i) * k;
    for (int c0 = 0; c0 < C; c0 += kChannelChunk) {
      softmax_row(out + i * uC, k, c0, std::min(C, c0 + kChannelChunk),
                  [&](int j) { return logits + (base + j) * uC; },
                  [&](int j) { return values + static_cast<std::size_t>(idx[base + j]) * uC; });
    }
  }
}

void softmax_points_weighted_sum(float* out, const float* logits, const float* values, int n,
                                 int C) {
  check(0, n, C, "softmax_points_weighted_sum");
  const auto uC = static_cast<std::size_t>(C);
  for (int c0 = 0; c0 < C; c0 += kChannelChunk) {
    softmax_row(out, n, c0, std::min(C, c0 + kChannelChunk),
                [&](int i) { return logits + static_cast<std::size_t>(i) * uC; },
                [&](int i) { return values + static_cast<std::size_t>(i) * uC; });
  }
}

void max_over_neighbours_reference(float* out, const float* in, int m, int k, int C) {
  for (int i = 0; i < m; ++i) {
    for (int c = 0; c < C; ++c) {
      float best = -std::numeric_limits<float>::infinity();
      for (int j = 0; j < k; ++j) best = std::max(best, in[(static_cast<std::size_t>(i) * k + j) * C + c]);
      out[static_cast<std::size_t>(i) * C + c] = best;
    }
  }
}

void softmax_weighted_sum_reference(float* out, const float* logits, const float* values, int m,
                                    int k, int C) {
  std::vector<double> w(static_cast<std::size_t>(k));
  for (int i = 0; i < m; ++i) {
    for (int c = 0; c < C; ++c) {
      auto at = [&](const float* t, int j) { return static_cast<double>(t[(static_cast<std::size_t>(i) * k + j) * C + c]); };
      double mx = at(logits, 0);
      for (int j = 1; j < k; ++j) mx = std::max(mx, at(logits, j));
      double sum = 0.0;
      for (int j = 0; j < k; ++j) sum += (w[j] = std::exp(at(logits, j) - mx));
      double acc = 0.0;
      for (int j = 0; j < k; ++j) acc += w[j] / sum * at(values, j);
      out[static_cast<std::size_t>(i) * C + c] = static_cast<float>(acc);
    }
  }
}

void softmax_points_weighted_sum_reference(float* out, const float* logits, const float* values,
                                           int n, int C) {
  // Pooling over points is the neighbour softmax of a single query with k = n.
  softmax_weighted_sum_reference(out, logits, values, 1, n, C);
}

}  // namespace dslo::kernels
