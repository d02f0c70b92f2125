#pragma once
// Dense (1x1 convolution / Linear) layers on row-major point-major arrays: the building block of
// every composite layer in kernels/layers/. A layer computes, per row (point or point pair),
//   y = act(W x + b),   W (out, in) row-major (PyTorch order), b (out).
// "Split first layer": W [a, b, c] = W_a a + W_b b + W_c c, where W_a, W_b, W_c are column slices
// of W; Dense::columns() gives such a slice so a per-point part can be computed once per point
// and gathered, instead of once per pair (docs/network.md "MLP").
//
// Determinism: the parallel variants cut the rows into blocks of a fixed size (kRowBlock) that
// does not depend on the thread count, so every output is bit-identical for any num_threads.
//
// No allocation, on any host: Eigen's matrix product packs its operands into blocks whose size
// it derives from the CPU's cache sizes, on the stack up to EIGEN_STACK_ALLOCATION_LIMIT (128 KiB)
// and on the heap above. A block never exceeds one operand (kc <= in, mc and nc <= rows or out),
// so linear() cuts the rows into chunks of at most kMaxProductFloats / in rows and refuses a
// weight larger than kMaxProductFloats: then no block can reach the limit, whatever the caches.
// (A 480 MiB L3 made Eigen choose 129 KiB blocks for 512 pair rows, and the frame allocated.)
//
// Which product runs: built with libxsmm (CMake DSLO_WITH_LIBXSMM, on where libxsmm is found),
// a Dense that carries its transposed weight (weight_t: the network binds one for every layer)
// is multiplied by a libxsmm JIT kernel, dispatched by shape on first use and looked up in
// libxsmm's registry afterwards (no allocation), because it ran the frame's products in ~0.7x
// Eigen's time and a whole frame in 0.72-0.84x at 1 thread (bench/PROFILE.md sections 9, 10);
// otherwise (no weight_t, no libxsmm, or a shape libxsmm declines) Eigen's. Either is
// deterministic per call, so the fixed row blocks keep results bit-identical for any thread
// count; the two differ from each other by rounding only (<= ~1e-6 relative).
#include <cstddef>

namespace dslo::kernels {

class Team;  // kernels/parallel.hpp

/// A view of one layer's weights (not owned).
struct Dense {
  const float* weight = nullptr;  ///< (out, ld) row-major; the layer uses columns [0, in)
  const float* bias = nullptr;    ///< (out) or nullptr
  int out = 0, in = 0;
  int ld = 0;  ///< row stride of `weight` [floats]; 0 means `in`
  /// W^T, (in, out) row-major (rows [0, in) used), the same values as `weight`, or nullptr: the
  /// libxsmm product's operand (see the header comment); without it the product is Eigen's.
  const float* weight_t = nullptr;

  [[nodiscard]] int stride() const { return ld > 0 ? ld : in; }
  /// Columns [first, first + count) of W, without the bias (rows of W^T).
  [[nodiscard]] Dense columns(int first, int count) const {
    return Dense{
        weight + first,
        nullptr,
        out,
        count,
        stride(),
        weight_t != nullptr ? weight_t + static_cast<std::ptrdiff_t>(first) * out : nullptr};
  }
};

/// The product linear() runs for a Dense with weight_t: "libxsmm" in a libxsmm build, else
/// "eigen" (a Dense without weight_t always gets Eigen's).
const char* product_library();

/// Whether linear() reads Dense::weight_t (a libxsmm build): weight binding makes the transposed
/// copies only then.
bool product_uses_weight_t();

enum class Activation { kNone, kRelu, kSigmoid, kTanh };

/// A chain of Dense layers, each followed by the same activation (ReLU for an "MLP [a, b, c]").
struct Mlp {
  static constexpr int kMaxLayers = 3;
  Dense layer[kMaxLayers];
  int depth = 0;
  [[nodiscard]] int in() const { return layer[0].in; }
  [[nodiscard]] int out() const { return layer[depth - 1].out; }
  [[nodiscard]] int max_width() const;  ///< widest output of any layer
};

/// Rows per block in every parallel layer kernel (fixed: results do not depend on thread count).
constexpr int kRowBlock = 128;

/// Most floats of one operand of a single matrix product (see the header comment): 128 KiB.
constexpr int kMaxProductFloats = 32768;

/// Serial. y (rows, ld_y) [= or +=] x (rows, ld_x)[:, 0:W.in] * W^T + b (b if W.bias != nullptr).
///   y  (rows, ld_y), columns [0, W.out) written
///   x  (rows, ld_x), columns [0, W.in) read
/// W.out * W.in <= kMaxProductFloats (std::invalid_argument otherwise).
void linear(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
            bool accumulate);

/// Serial. In place: y[r, c] = act(y[r, c]) for r < rows, c < cols.
void activate(float* y, int ld_y, int rows, int cols, Activation act);

/// Serial. y = act(x W^T + b).
void dense(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w, Activation act);

/// Floats of scratch mlp() needs for `rows` rows: two ping-pong buffers of the widest layer.
std::size_t mlp_scratch_floats(const Mlp& mlp, int rows);

/// Serial. y (rows, ld_y) = MLP(x (rows, ld_x)), every layer followed by `act`.
/// scratch: mlp_scratch_floats(mlp, rows) floats (unused when depth == 1).
void mlp(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m, Activation act,
         float* scratch);

/// Parallel over fixed row blocks: y = act(x W^T + b), or y += x W^T (+ b) before act when
/// `accumulate` (act then applies to the sum).
void dense_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
                    Activation act, bool accumulate, int num_threads);

/// The same, this team thread's share of the row blocks only (inside a region; no barrier).
void dense_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Dense& w,
                    Activation act, bool accumulate, Team& team);

/// Floats of scratch mlp_parallel() needs (per thread, times threads).
std::size_t mlp_parallel_scratch_floats(const Mlp& m, int num_threads);

/// Parallel over fixed row blocks: y = MLP(x). scratch: mlp_parallel_scratch_floats(m, threads).
void mlp_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m,
                  Activation act, float* scratch, int num_threads);
/// The same, this team thread's share of the row blocks only (inside a region; no barrier).
void mlp_parallel(float* y, int ld_y, const float* x, int ld_x, int rows, const Mlp& m,
                  Activation act, float* scratch, Team& team);

// ---- Training (python/dslo_train/fast.py, through the bindings): the weight gradient ----------

/// Rows per chunk of linear_weight_gradient(): each chunk's partial sum is computed on its own
/// and the chunks are added in chunk order, so the result does not depend on the thread count.
constexpr int kGradientChunkRows = 4096;

/// Floats of scratch linear_weight_gradient() needs: one (out, in) partial a chunk after the first.
std::size_t linear_weight_gradient_scratch_floats(int rows, int out, int in);

/// Parallel over fixed chunks of kGradientChunkRows rows: the weight gradient of linear(),
///   dw (out, in) = dy (rows, out)^T x (rows, in),   all three contiguous row-major,
/// chunk 0 into dw, chunk c > 0 into scratch, then dw += chunk 1, chunk 2, ... in order
/// (bit-identical for any num_threads). In a libxsmm build each chunk runs JIT kernels that read
/// dy transposed in place (LIBXSMM_GEMM_FLAG_TRANS_B) over sub-blocks of rows, accumulating in
/// the chunk's sum: on a Zen 5 core 129-178 GFLOP/s at the trainer's 64-144-channel shapes and
/// 63-112 at its 3-8-channel ones, where torch's MKL ran at 60-82 and 4-30 and Eigen's product of
/// the same reduction at 58-98 (python/README.md, "Trainer throughput"); else, or where libxsmm
/// declines the shape, Eigen's product (which may allocate its blocks: training only, never in a
/// frame). rows >= 1, out, in >= 1.
void linear_weight_gradient(float* dw, const float* dy, const float* x, int rows, int out, int in,
                            float* scratch, int num_threads);

/// Plain serial reference of linear_weight_gradient(): double accumulation. dw (out, in).
void linear_weight_gradient_reference(float* dw, const float* dy, const float* x, int rows,
                                      int out, int in);

/// Plain serial reference of dense(): triple loop in double accumulation. y (rows, w.out)
/// contiguous, x (rows, ld_x). Allocates nothing.
void dense_reference(float* y, const float* x, int ld_x, int rows, const Dense& w, Activation act);

}  // namespace dslo::kernels
