// Gathers and pair inputs. Compiled with -ffp-contract=off: pair_geometry's |q - p| must round
// like the reference's sqrt((dx*dx + dy*dy) + dz*dz).
#include "kernels/gather.hpp"

#include <cmath>
#include <cstring>

namespace dslo::kernels {

void gather_rows(float* out, int ld_out, const float* src, int c, const Index* idx, int count) {
  for (int r = 0; r < count; ++r)
    std::memcpy(out + sz(r) * sz(ld_out), src + sz(idx[r]) * sz(c), sz(c) * sizeof(float));
}

void copy_rows(float* out, int ld_out, const float* src, int ld_src, int rows, int cols) {
  for (int r = 0; r < rows; ++r)
    std::memcpy(out + sz(r) * sz(ld_out), src + sz(r) * sz(ld_src), sz(cols) * sizeof(float));
}

void relative_xyz(float* out, int ld_out, const float* xyz, const Index* idx, const float* centres,
                  int m, int k) {
  for (int i = 0; i < m; ++i) {
    const float* c = centres + 3 * sz(i);
    for (int j = 0; j < k; ++j) {
      const std::size_t r = sz(i) * sz(k) + sz(j);
      const float* x = xyz + 3 * sz(idx[r]);
      float* o = out + r * sz(ld_out);
      o[0] = x[0] - c[0];
      o[1] = x[1] - c[1];
      o[2] = x[2] - c[2];
    }
  }
}

void pair_geometry(float* out, const float* p, const float* q, const Index* idx, int m, int k) {
  for (int i = 0; i < m; ++i) {
    const float* pi = p + 3 * sz(i);
    for (int j = 0; j < k; ++j) {
      const std::size_t r = sz(i) * sz(k) + sz(j);
      const float* qj = q + 3 * sz(idx[r]);
      float* g = out + 10 * r;
      const float vx = qj[0] - pi[0], vy = qj[1] - pi[1], vz = qj[2] - pi[2];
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

}  // namespace dslo::kernels
