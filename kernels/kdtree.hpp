#pragma once
// The library's own 3-D KD tree for exact k-NN (backend KnnBackend::kKdTree of KnnIndex).
// Internal to dslo_kernels: use it through KnnIndex (knn.hpp).
//
// Exact by construction, without margins: a cell is skipped only when the float32 lower bound
// of its box, ((ex*ex + ey*ey) + ez*ez) with e the per-axis gap to the box, exceeds the current
// k-th distance. Float subtraction, squaring and addition are monotone, so that bound never
// exceeds the computed d2 = (dx*dx + dy*dy) + dz*dz of any point inside the box; cells whose
// bound equals the k-th distance are still visited (they may hold a lower-index tie). Candidates
// are ranked by (d2, index), so the result equals the brute-force one for any visiting order.
#include <cstddef>
#include <limits>
#include <vector>

#include "kernels/types.hpp"

namespace dslo::kernels::detail {

/// A (d2, index) buffer of at most k entries, sorted by the tie rule (nearer, then lower index).
struct SortedBuffer {
  float* d2;
  Index* idx;
  int k;
  int count = 0;

  /// k-th distance, +inf until k entries are held.
  float worst() const { return count < k ? std::numeric_limits<float>::infinity() : d2[k - 1]; }
  bool before(float d, Index i, int p) const { return d < d2[p] || (d == d2[p] && i < idx[p]); }
  /// Inserts (d, i) if it ranks before the current k-th (any arrival order).
  void insert(float d, Index i) {
    int p;
    if (count < k) {
      p = count++;
    } else {
      if (!before(d, i, k - 1)) return;
      p = k - 1;
    }
    while (p > 0 && before(d, i, p - 1)) {
      d2[p] = d2[p - 1];
      idx[p] = idx[p - 1];
      --p;
    }
    d2[p] = d;
    idx[p] = i;
  }
};

class KdTree {
 public:
  static constexpr int kLeafSize = 16;

  /// Allocates for sets of up to max_n points: build() then allocates nothing.
  void reserve(int max_n);
  /// Builds over xyz (n, 3), n >= 1: median splits on the widest axis (ties in coordinate
  /// broken by index, so the tree is a pure function of the input). O(n log n).
  void build(const float* xyz, int n);
  bool built() const { return n_ > 0; }
  void clear() { n_ = 0; }
  /// The min(k, n) nearest of q into buf (buf.k == min(k, n)). Allocates nothing. Const and
  /// safe to call concurrently.
  void search(const float* q, SortedBuffer& buf) const;

 private:
  struct Node {
    float lo[3], hi[3];  // bounding box of the node's points [m]
    int begin, end;      // range in tree order
    int left, right;     // children, -1 for a leaf
  };
  int n_ = 0;
  std::vector<Node> nodes_;
  std::vector<Index> order_;   // tree order -> original index
  std::vector<float> txyz_;    // (n, 3) points in tree order
  int build_node(int begin, int end, const float* xyz);
  float box_bound(const Node& node, const float* q) const;
};

}  // namespace dslo::kernels::detail
