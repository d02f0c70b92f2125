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
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "kernels/types.hpp"

namespace dslo::kernels::detail {

/// The k best (d2, index) candidates so far, sorted by the tie rule (nearer, then lower index).
/// Each candidate is one 64-bit key, d2's bits above the index: d2 >= 0 is never NaN or -0
/// here, and the bit patterns of non-negative floats order like their values, so one integer
/// comparison ranks (d2, index) exactly and an insertion shifts one array.
struct SortedBuffer {
  std::uint64_t* keys;  ///< (k) storage, caller-owned
  int k;
  int count = 0;
  float worst_d2 = std::numeric_limits<float>::infinity();  ///< k-th distance once full

  static std::uint64_t key(float d2, Index i) {
    std::uint32_t bits;
    std::memcpy(&bits, &d2, sizeof bits);
    return (static_cast<std::uint64_t>(bits) << 32) | static_cast<std::uint32_t>(i);
  }
  static float d2_of(std::uint64_t key) {
    const auto bits = static_cast<std::uint32_t>(key >> 32);
    float d2;
    std::memcpy(&d2, &bits, sizeof d2);
    return d2;
  }
  static Index index_of(std::uint64_t key) { return static_cast<Index>(key & 0xFFFFFFFFu); }

  /// k-th distance, +inf until k entries are held.
  float worst() const { return worst_d2; }

  /// Inserts (d, i) if it ranks before the current k-th (any arrival order).
  void insert(float d, Index i) {
    const std::uint64_t c = key(d, i);
    int p;
    if (count < k) {
      p = count++;
    } else {
      if (c >= keys[k - 1]) return;
      p = k - 1;
    }
    while (p > 0 && keys[p - 1] > c) {
      keys[p] = keys[p - 1];
      --p;
    }
    keys[p] = c;
    if (count == k) worst_d2 = d2_of(keys[k - 1]);
  }

  /// Writes the held entries, best first: idx (count), d2 (count) or nullptr.
  void unpack(Index* idx, float* d2) const {
    for (int j = 0; j < count; ++j) {
      idx[j] = index_of(keys[j]);
      if (d2 != nullptr) d2[j] = d2_of(keys[j]);
    }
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
  struct Record {
    float c[3];
    Index idx;
  };
  int n_ = 0;
  std::vector<Node> nodes_;
  std::vector<Record> work_;   // build scratch: the points being partitioned
  std::vector<Index> order_;   // tree order -> original index
  std::vector<float> tx_, ty_, tz_;  // (n) coordinates in tree order, a leaf's points contiguous
  int build_node(int begin, int end);
  void scan_leaf(const Node& leaf, const float* q, SortedBuffer& buf) const;
};

}  // namespace dslo::kernels::detail
