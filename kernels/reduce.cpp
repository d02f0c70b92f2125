// Reductions. Compiled with -fno-trapping-math (kernels/CMakeLists.txt): the softmax loops call
// exp_nonpositive(), whose float -> int conversion GCC keeps scalar while FP traps are honoured;
// the flag changes no value, only trap semantics, and lets those loops vectorise.
#include "kernels/reduce.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/fast_exp.hpp"

namespace dslo::kernels {
namespace {

void check(int k, int c, const char* what) {
  if (k < 1 || c < 0 || c > kReduceMaxChannels)
    throw std::invalid_argument(
        std::string("dslo::kernels::") + what +
        ": need k >= 1 and 0 <= c <= " + std::to_string(kReduceMaxChannels));
}

// best[ch] = max(best[ch], row[ch]) for ch < c, std::max's result (NaN included) spelled out:
// through std::max's references GCC 12 kept the softmaxes' max loops scalar, with a branch per
// element (~45 % of softmax_weighted_sum's time); as values on a row pointer they vectorise.
inline void max_into(float* best, const float* row, int c) {
  for (int ch = 0; ch < c; ++ch) {
    const float b = best[ch], v = row[ch];
    best[ch] = b < v ? v : b;
  }
}

}  // namespace

void max_over_neighbours(float* out, int ld_out, const float* in, int ld_in, int m, int k, int c) {
  for (int i = 0; i < m; ++i) {
    float* dst = out + sz(i) * sz(ld_out);
    const float* src = in + sz(i) * sz(k) * sz(ld_in);
    std::copy(src, src + c, dst);
    for (int j = 1; j < k; ++j) {
      const float* row = src + sz(j) * sz(ld_in);
      for (int ch = 0; ch < c; ++ch) dst[ch] = std::max(dst[ch], row[ch]);
    }
  }
}

void softmax_weighted_sum(float* out, int ld_out, const float* logits, int ld_logits,
                          const float* values, int ld_values, const Index* idx, int m, int k,
                          int c) {
  check(k, c, "softmax_weighted_sum");
  float max_a[kReduceMaxChannels], sum_e[kReduceMaxChannels], acc[kReduceMaxChannels];
  for (int i = 0; i < m; ++i) {
    const float* a = logits + sz(i) * sz(k) * sz(ld_logits);
    std::copy(a, a + c, max_a);
    for (int j = 1; j < k; ++j) max_into(max_a, a + sz(j) * sz(ld_logits), c);
    std::fill(sum_e, sum_e + c, 0.f);
    std::fill(acc, acc + c, 0.f);
    for (int j = 0; j < k; ++j) {
      const float* aj = a + sz(j) * sz(ld_logits);
      const std::size_t pair = sz(i) * sz(k) + sz(j);
      const float* vj = values + (idx != nullptr ? sz(idx[pair]) : pair) * sz(ld_values);
      for (int ch = 0; ch < c; ++ch) {
        const float e = exp_nonpositive(aj[ch] - max_a[ch]);
        sum_e[ch] += e;
        acc[ch] += e * vj[ch];
      }
    }
    float* dst = out + sz(i) * sz(ld_out);
    for (int ch = 0; ch < c; ++ch) dst[ch] = acc[ch] / sum_e[ch];
  }
}

void softmax_points_weighted_sum(float* out, const float* logits, const float* values, int n,
                                 int c) {
  check(n, c, "softmax_points_weighted_sum");
  float max_m[kReduceMaxChannels], sum_e[kReduceMaxChannels];
  std::copy(logits, logits + c, max_m);
  for (int i = 1; i < n; ++i) max_into(max_m, logits + sz(i) * sz(c), c);
  std::fill(sum_e, sum_e + c, 0.f);
  std::fill(out, out + c, 0.f);
  for (int i = 0; i < n; ++i)
    for (int ch = 0; ch < c; ++ch) {
      const std::size_t e = sz(i) * sz(c) + sz(ch);
      const float ex = exp_nonpositive(logits[e] - max_m[ch]);
      sum_e[ch] += ex;
      out[ch] += ex * values[e];
    }
  for (int ch = 0; ch < c; ++ch) out[ch] /= sum_e[ch];
}

void max_over_neighbours_reference(float* out, const float* in, int m, int k, int c) {
  for (int i = 0; i < m; ++i)
    for (int ch = 0; ch < c; ++ch) {
      float best = in[sz(i) * sz(k) * sz(c) + sz(ch)];
      for (int j = 1; j < k; ++j)
        best = std::max(best, in[(sz(i) * sz(k) + sz(j)) * sz(c) + sz(ch)]);
      out[sz(i) * sz(c) + sz(ch)] = best;
    }
}

void softmax_weighted_sum_reference(float* out, const float* logits, const float* values,
                                    const Index* idx, int m, int k, int c) {
  std::vector<double> w(sz(k));
  for (int i = 0; i < m; ++i)
    for (int ch = 0; ch < c; ++ch) {
      auto logit = [&](int j) {
        return static_cast<double>(logits[(sz(i) * sz(k) + sz(j)) * sz(c) + sz(ch)]);
      };
      auto value = [&](int j) {
        const std::size_t pair = sz(i) * sz(k) + sz(j);
        return static_cast<double>(
            values[(idx != nullptr ? sz(idx[pair]) : pair) * sz(c) + sz(ch)]);
      };
      double mx = logit(0);
      for (int j = 1; j < k; ++j) mx = std::max(mx, logit(j));
      double sum = 0.0;
      for (int j = 0; j < k; ++j) sum += (w[sz(j)] = std::exp(logit(j) - mx));
      double acc = 0.0;
      for (int j = 0; j < k; ++j) acc += w[sz(j)] / sum * value(j);
      out[sz(i) * sz(c) + sz(ch)] = static_cast<float>(acc);
    }
}

void softmax_points_weighted_sum_reference(float* out, const float* logits, const float* values,
                                           int n, int c) {
  // Pooling over points is the neighbour softmax of a single query with k = n.
  softmax_weighted_sum_reference(out, logits, values, nullptr, 1, n, c);
}

}  // namespace dslo::kernels
