// Gathers and pair inputs. Compiled with -ffp-contract=off: pair_geometry's |q - p| must round
// like the reference's sqrt((dx*dx + dy*dy) + dz*dz).
#include "kernels/gather.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#include "kernels/internal.hpp"

namespace dslo::kernels {
namespace {

const float* part_row(const InputPart& p, const Index* idx, int i, int k, int j) {
  const std::size_t stride = static_cast<std::size_t>(p.stride > 0 ? p.stride : p.width);
  std::size_t row = 0;
  switch (p.source) {
    case PartSource::kPerQuery: row = static_cast<std::size_t>(i); break;
    case PartSource::kPerNeighbour: row = static_cast<std::size_t>(idx[static_cast<std::size_t>(i) * k + j]); break;
    case PartSource::kPerPair: row = static_cast<std::size_t>(i) * k + j; break;
  }
  return p.data + row * stride;
}

}  // namespace

void check_parts(const InputPart* parts, int num_parts, int total_width, bool have_idx,
                 const char* what) {
  for (int p = 0; p < num_parts; ++p) {
    const InputPart& part = parts[p];
    if (part.width < 0 || part.column < 0 || part.column + part.width > total_width ||
        (part.stride != 0 && part.stride < part.width) || (part.width > 0 && part.data == nullptr)) {
      throw std::invalid_argument(std::string("dslo::kernels::") + what + ": part " +
                                  std::to_string(p) + " does not fit the input");
    }
    if (part.source == PartSource::kPerNeighbour && !have_idx) {
      throw std::invalid_argument(std::string("dslo::kernels::") + what +
                                  ": per-neighbour part without neighbour indices");
    }
    // Quadratic, allocation-free overlap check: there are a handful of parts.
    for (int o = 0; o < p; ++o) {
      const InputPart& other = parts[o];
      if (part.column < other.column + other.width && other.column < part.column + part.width) {
        throw std::invalid_argument(std::string("dslo::kernels::") + what + ": parts " +
                                    std::to_string(o) + " and " + std::to_string(p) + " overlap");
      }
    }
  }
}

void gather_rows(float* out, const float* src, int C, const Index* idx, int count,
                 int num_threads) {
  const auto width = static_cast<std::size_t>(C);
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int r = 0; r < count; ++r) {
    std::memcpy(out + static_cast<std::size_t>(r) * width,
                src + static_cast<std::size_t>(idx[r]) * width, width * sizeof(float));
  }
}

void relative_xyz(float* out, const float* xyz, const Index* idx, const float* centres, int m,
                  int k) {
  for (int i = 0; i < m; ++i) {
    const float* c = centres + 3 * static_cast<std::size_t>(i);
    for (int j = 0; j < k; ++j) {
      const std::size_t r = static_cast<std::size_t>(i) * k + j;
      const float* x = xyz + 3 * static_cast<std::size_t>(idx[r]);
      out[3 * r] = x[0] - c[0];
      out[3 * r + 1] = x[1] - c[1];
      out[3 * r + 2] = x[2] - c[2];
    }
  }
}

void pair_geometry(float* out, const float* p, const float* q, const Index* idx, int m, int k) {
  for (int i = 0; i < m; ++i) {
    const float* pi = p + 3 * static_cast<std::size_t>(i);
    for (int j = 0; j < k; ++j) {
      const std::size_t r = static_cast<std::size_t>(i) * k + j;
      const float* qj = q + 3 * static_cast<std::size_t>(idx[r]);
      float* g = out + 10 * r;
      const float vx = qj[0] - pi[0];
      const float vy = qj[1] - pi[1];
      const float vz = qj[2] - pi[2];
      g[0] = pi[0];
      g[1] = pi[1];
      g[2] = pi[2];
      g[3] = qj[0];
      g[4] = qj[1];
      g[5] = qj[2];
      g[6] = vx;
      g[7] = vy;
      g[8] = vz;
      g[9] = std::sqrt((vx * vx + vy * vy) + vz * vz);
    }
  }
}

void concat_pair_input(float* out, int out_width, const InputPart* parts, int num_parts,
                       const Index* idx, int m, int k, int num_threads) {
  check_parts(parts, num_parts, out_width, idx != nullptr, "concat_pair_input");
  const auto width = static_cast<std::size_t>(out_width);
#pragma omp parallel for schedule(static) num_threads(resolve_threads(num_threads))
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < k; ++j) {
      float* row = out + (static_cast<std::size_t>(i) * k + j) * width;
      std::fill(row, row + width, 0.f);
      for (int p = 0; p < num_parts; ++p) {
        const InputPart& part = parts[p];
        std::memcpy(row + part.column, part_row(part, idx, i, k, j),
                    static_cast<std::size_t>(part.width) * sizeof(float));
      }
    }
  }
}

}  // namespace dslo::kernels
