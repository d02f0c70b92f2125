// Point-wise MLPs as row-block GEMMs. FMA contraction is allowed here (no selection depends on
// these values); determinism comes from fixed row blocks, see mlp.hpp.
#include "kernels/mlp.hpp"

#include <omp.h>

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/internal.hpp"

namespace dslo::kernels {
namespace {

using Stride = Eigen::OuterStride<>;
using ConstStridedMap = Eigen::Map<const MatrixRM, 0, Stride>;
using RowVectorMap = Eigen::Map<const Eigen::RowVectorXf>;

void check_chain(const DenseLayer* layers, int num_layers, const char* what) {
  if (num_layers < 1) throw std::invalid_argument(std::string("dslo::kernels::") + what + ": no layers");
  for (int l = 0; l < num_layers; ++l) {
    const DenseLayer& L = layers[l];
    if (L.weight == nullptr || L.out < 1 || L.in < 1 || (l > 0 && L.in != layers[l - 1].out)) {
      throw std::invalid_argument(std::string("dslo::kernels::") + what + ": layer " +
                                  std::to_string(l) + " does not chain (in " +
                                  std::to_string(L.in) + ", out " + std::to_string(L.out) + ")");
    }
  }
}

int widest(const DenseLayer* layers, int num_layers) {
  int w = 1;
  for (int l = 0; l < num_layers; ++l) w = std::max(w, layers[l].out);
  return w;
}

inline std::size_t block_buffer_floats(const DenseLayer* layers, int num_layers) {
  return static_cast<std::size_t>(kMlpRowBlock) * static_cast<std::size_t>(widest(layers, num_layers));
}

// Y (rows, L.out) = act(X W^T + b) for X (rows, L.in) with row stride x_stride.
void apply_layer(float* y, const float* x, int x_stride, int rows, const DenseLayer& L, bool relu) {
  const ConstStridedMap X(x, rows, L.in, Stride(x_stride));
  const ConstMapRM W(L.weight, L.out, L.in);
  MapRM Y(y, rows, L.out);
  Y.noalias() = X * W.transpose();
  if (L.bias != nullptr) Y.rowwise() += RowVectorMap(L.bias, L.out);
  if (relu) Y = Y.cwiseMax(0.f);
}

// Runs layers[first..num_layers) on cur (rows, layers[first].in, contiguous unless cur_stride
// says otherwise), ping-ponging through a and b, the last layer writing to out.
void run_layers(float* out, const float* cur, int cur_stride, int rows, const DenseLayer* layers,
                int first, int num_layers, LastActivation last, float* a, float* b) {
  for (int l = first; l < num_layers; ++l) {
    const bool is_last = l == num_layers - 1;
    float* dst = is_last ? out : ((l - first) % 2 == 0 ? a : b);
    apply_layer(dst, cur, cur_stride, rows, layers[l], !is_last || last == LastActivation::kRelu);
    cur = dst;
    cur_stride = layers[l].out;
  }
}

// Y (rows, out0) (+)= X_p W_p^T for one part, X_p = part rows [r0, r0 + rows) of its own table.
void accumulate_part(float* y, int rows, int r0, const InputPart& p, const DenseLayer& L0, bool add) {
  const int stride = p.stride > 0 ? p.stride : p.width;
  const ConstStridedMap X(p.data + static_cast<std::size_t>(r0) * stride, rows, p.width, Stride(stride));
  const ConstStridedMap W(L0.weight + p.column, L0.out, p.width, Stride(L0.in));
  MapRM Y(y, rows, L0.out);
  if (add) {
    Y.noalias() += X * W.transpose();
  } else {
    Y.noalias() = X * W.transpose();
  }
}

// Sum over the parts of one source for rows [r0, r0 + rows); zero when there is none.
void sum_parts(float* y, int rows, int r0, const InputPart* parts, int num_parts, PartSource source,
               const DenseLayer& L0) {
  bool any = false;
  for (int p = 0; p < num_parts; ++p) {
    if (parts[p].source != source || parts[p].width == 0) continue;
    accumulate_part(y, rows, r0, parts[p], L0, any);
    any = true;
  }
  if (!any) std::fill(y, y + static_cast<std::size_t>(rows) * L0.out, 0.f);
}

bool has_source(const InputPart* parts, int num_parts, PartSource source) {
  for (int p = 0; p < num_parts; ++p) {
    if (parts[p].source == source && parts[p].width > 0) return true;
  }
  return false;
}

inline int num_blocks(int rows) { return (rows + kMlpRowBlock - 1) / kMlpRowBlock; }

}  // namespace

std::size_t mlp_workspace_floats(const DenseLayer* layers, int num_layers, int num_threads) {
  return 2 * block_buffer_floats(layers, num_layers) * static_cast<std::size_t>(resolve_threads(num_threads));
}

void mlp_forward(float* out, const float* in, int in_stride, int rows, const DenseLayer* layers,
                 int num_layers, LastActivation last, float* workspace, int num_threads) {
  check_chain(layers, num_layers, "mlp_forward");
  if (rows <= 0) return;
  const int stride = in_stride > 0 ? in_stride : layers[0].in;
  const int out_width = layers[num_layers - 1].out;
  const std::size_t per_buffer = block_buffer_floats(layers, num_layers);
#pragma omp parallel num_threads(resolve_threads(num_threads))
  {
    float* a = workspace + 2 * per_buffer * static_cast<std::size_t>(omp_get_thread_num());
    float* b = a + per_buffer;
#pragma omp for schedule(static)
    for (int blk = 0; blk < num_blocks(rows); ++blk) {
      const int r0 = blk * kMlpRowBlock;
      const int nr = std::min(kMlpRowBlock, rows - r0);
      run_layers(out + static_cast<std::size_t>(r0) * out_width, in + static_cast<std::size_t>(r0) * stride,
                 stride, nr, layers, 0, num_layers, last, a, b);
    }
  }
}

std::size_t pair_mlp_workspace_floats(const InputPart* parts, int num_parts, int m,
                                      int n_neighbour_rows, const DenseLayer* layers,
                                      int num_layers, int num_threads) {
  const auto out0 = static_cast<std::size_t>(num_layers > 0 ? layers[0].out : 0);
  std::size_t floats = mlp_workspace_floats(layers, num_layers, num_threads);
  if (has_source(parts, num_parts, PartSource::kPerQuery)) floats += static_cast<std::size_t>(std::max(0, m)) * out0;
  if (has_source(parts, num_parts, PartSource::kPerNeighbour)) {
    floats += static_cast<std::size_t>(std::max(0, n_neighbour_rows)) * out0;
  }
  return floats;
}

void pair_mlp_forward(float* out, const InputPart* parts, int num_parts, const Index* idx, int m,
                      int k, int n_neighbour_rows, const DenseLayer* layers, int num_layers,
                      LastActivation last, float* workspace, int num_threads) {
  check_chain(layers, num_layers, "pair_mlp_forward");
  check_parts(parts, num_parts, layers[0].in, idx != nullptr, "pair_mlp_forward");
  if (k < 1) throw std::invalid_argument("dslo::kernels::pair_mlp_forward: k < 1");
  if (m <= 0) return;
  const DenseLayer& L0 = layers[0];
  const auto out0 = static_cast<std::size_t>(L0.out);
  const bool per_query = has_source(parts, num_parts, PartSource::kPerQuery);
  const bool per_neighbour = has_source(parts, num_parts, PartSource::kPerNeighbour);
  // Workspace: [per-query partials (m, out0)] [per-neighbour partials (n, out0)] [thread blocks]
  float* pq = workspace;
  float* pn = pq + (per_query ? static_cast<std::size_t>(m) * out0 : 0);
  float* blocks = pn + (per_neighbour ? static_cast<std::size_t>(n_neighbour_rows) * out0 : 0);
  const std::size_t per_buffer = block_buffer_floats(layers, num_layers);
  const int pairs = m * k;
  const int out_width = layers[num_layers - 1].out;
  const bool relu0 = num_layers > 1 || last == LastActivation::kRelu;
#pragma omp parallel num_threads(resolve_threads(num_threads))
  {
    float* a = blocks + 2 * per_buffer * static_cast<std::size_t>(omp_get_thread_num());
    float* b = a + per_buffer;
    // Stage 1: the per-query and per-neighbour partials, one GEMM per fixed block of their rows.
    if (per_query) {
#pragma omp for schedule(static)
      for (int blk = 0; blk < num_blocks(m); ++blk) {
        const int r0 = blk * kMlpRowBlock;
        sum_parts(pq + r0 * out0, std::min(kMlpRowBlock, m - r0), r0, parts, num_parts,
                  PartSource::kPerQuery, L0);
      }
    }
    if (per_neighbour) {
#pragma omp for schedule(static)
      for (int blk = 0; blk < num_blocks(n_neighbour_rows); ++blk) {
        const int r0 = blk * kMlpRowBlock;
        sum_parts(pn + r0 * out0, std::min(kMlpRowBlock, n_neighbour_rows - r0), r0, parts,
                  num_parts, PartSource::kPerNeighbour, L0);
      }
    }
    // (the implicit barrier of each omp for makes the partials visible here)
    // Stage 2: per fixed block of pair rows, the per-pair GEMM plus the broadcast partials,
    // then the rest of the chain.
#pragma omp for schedule(static)
    for (int blk = 0; blk < num_blocks(pairs); ++blk) {
      const int r0 = blk * kMlpRowBlock;
      const int nr = std::min(kMlpRowBlock, pairs - r0);
      float* h = num_layers == 1 ? out + static_cast<std::size_t>(r0) * out_width : a;
      sum_parts(h, nr, r0, parts, num_parts, PartSource::kPerPair, L0);
      for (int r = 0; r < nr; ++r) {
        const int pair = r0 + r;
        float* row = h + static_cast<std::size_t>(r) * out0;
        if (per_query) {
          const float* q = pq + static_cast<std::size_t>(pair / k) * out0;
          for (std::size_t c = 0; c < out0; ++c) row[c] += q[c];
        }
        if (per_neighbour) {
          const float* nb = pn + static_cast<std::size_t>(idx[pair]) * out0;
          for (std::size_t c = 0; c < out0; ++c) row[c] += nb[c];
        }
        if (L0.bias != nullptr) {
          for (std::size_t c = 0; c < out0; ++c) row[c] += L0.bias[c];
        }
        if (relu0) {
          for (std::size_t c = 0; c < out0; ++c) row[c] = std::max(row[c], 0.f);
        }
      }
      if (num_layers > 1) {
        run_layers(out + static_cast<std::size_t>(r0) * out_width, h, L0.out, nr, layers, 1,
                   num_layers, last, b, a);
      }
    }
  }
}

void mlp_reference(float* out, const float* in, int rows, const DenseLayer* layers,
                   int num_layers, LastActivation last) {
  check_chain(layers, num_layers, "mlp_reference");
  std::vector<float> cur(in, in + static_cast<std::size_t>(rows) * layers[0].in);
  for (int l = 0; l < num_layers; ++l) {
    const DenseLayer& L = layers[l];
    const bool relu = l < num_layers - 1 || last == LastActivation::kRelu;
    std::vector<float> next(static_cast<std::size_t>(rows) * L.out);
    for (int r = 0; r < rows; ++r) {
      for (int o = 0; o < L.out; ++o) {
        double acc = L.bias != nullptr ? static_cast<double>(L.bias[o]) : 0.0;
        for (int i = 0; i < L.in; ++i) {
          acc += static_cast<double>(L.weight[static_cast<std::size_t>(o) * L.in + i]) *
                 static_cast<double>(cur[static_cast<std::size_t>(r) * L.in + i]);
        }
        const float v = static_cast<float>(acc);
        next[static_cast<std::size_t>(r) * L.out + o] = relu ? std::max(v, 0.f) : v;
      }
    }
    cur.swap(next);
  }
  std::copy(cur.begin(), cur.end(), out);
}

}  // namespace dslo::kernels
