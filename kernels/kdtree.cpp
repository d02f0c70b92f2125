// The library's exact KD tree. Compiled with -ffp-contract=off: its bounds and distances are
// the exact float32 formula (see kdtree.hpp for why the pruning is exact).
#include "kernels/kdtree.hpp"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <limits>

namespace dslo::kernels::detail {

void KdTree::reserve(int max_n) {
  const auto cap = static_cast<std::size_t>(std::max(1, max_n));
  // A tree over n points with leaves of >= kLeafSize/2 points has < 4n / kLeafSize + 1 nodes.
  nodes_.reserve(4 * cap / kLeafSize + 2);
  work_.reserve(cap);
  order_.reserve(cap);
  tx_.reserve(cap);
  ty_.reserve(cap);
  tz_.reserve(cap);
}

void KdTree::build(const float* xyz, int n) {
  n_ = n;
  const auto un = static_cast<std::size_t>(n);
  // The build permutes self-contained records, not indices into xyz: the selection's
  // comparisons then read contiguous memory instead of chasing an index per comparison.
  work_.resize(un);
  for (std::size_t i = 0; i < un; ++i) {
    work_[i] = Record{{xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]}, static_cast<Index>(i)};
  }
  nodes_.clear();
  build_node(0, n);
  order_.resize(un);
  tx_.resize(un);
  ty_.resize(un);
  tz_.resize(un);
  for (std::size_t t = 0; t < un; ++t) {
    order_[t] = work_[t].idx;
    tx_[t] = work_[t].c[0];
    ty_[t] = work_[t].c[1];
    tz_[t] = work_[t].c[2];
  }
}

int KdTree::build_node(int begin, int end) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back(Node{});  // within the reserved capacity when reserve() saw n
  Node node{};
  for (int a = 0; a < 3; ++a) {
    node.lo[a] = std::numeric_limits<float>::infinity();
    node.hi[a] = -std::numeric_limits<float>::infinity();
  }
  for (int t = begin; t < end; ++t) {
    const float* p = work_[static_cast<std::size_t>(t)].c;
    for (int a = 0; a < 3; ++a) {
      node.lo[a] = std::min(node.lo[a], p[a]);
      node.hi[a] = std::max(node.hi[a], p[a]);
    }
  }
  node.begin = begin;
  node.end = end;
  node.left = node.right = -1;
  if (end - begin > kLeafSize) {
    int axis = 0;
    for (int a = 1; a < 3; ++a) {
      if (node.hi[a] - node.lo[a] > node.hi[axis] - node.lo[axis]) axis = a;
    }
    const int mid = begin + (end - begin) / 2;
    Record* first = work_.data();
    // Ties in the coordinate go by index, so the tree is a pure function of the input.
    std::nth_element(first + begin, first + mid, first + end, [axis](const Record& p, const Record& q) {
      return p.c[axis] < q.c[axis] || (p.c[axis] == q.c[axis] && p.idx < q.idx);
    });
    node.left = build_node(begin, mid);
    node.right = build_node(mid, end);
  }
  nodes_[static_cast<std::size_t>(id)] = node;
  return id;
}

namespace {

// Float32 lower bound of d2 from q to any point of the box [lo, hi] (see kdtree.hpp).
inline float box_bound(const float* lo, const float* hi, const float* q) {
  float e[3];
  for (int a = 0; a < 3; ++a) e[a] = q[a] < lo[a] ? lo[a] - q[a] : (q[a] > hi[a] ? q[a] - hi[a] : 0.f);
  return (e[0] * e[0] + e[1] * e[1]) + e[2] * e[2];
}

}  // namespace

#if defined(__AVX512F__)
// A leaf holds at most kLeafSize == 16 points: one masked AVX-512 step computes all their
// distances (separate multiply and add instructions: the scalar rounding, d = q - p), then the
// few candidates not beyond the k-th distance are inserted in lane order.
static_assert(KdTree::kLeafSize <= 16, "a leaf must fit one AVX-512 vector");
void KdTree::scan_leaf(const Node& leaf, const float* q, SortedBuffer& buf) const {
  const int len = leaf.end - leaf.begin;
  const auto valid = static_cast<__mmask16>((1u << len) - 1u);
  const auto b = static_cast<std::size_t>(leaf.begin);
  const __m512 dx = _mm512_sub_ps(_mm512_set1_ps(q[0]), _mm512_maskz_loadu_ps(valid, &tx_[b]));
  const __m512 dy = _mm512_sub_ps(_mm512_set1_ps(q[1]), _mm512_maskz_loadu_ps(valid, &ty_[b]));
  const __m512 dz = _mm512_sub_ps(_mm512_set1_ps(q[2]), _mm512_maskz_loadu_ps(valid, &tz_[b]));
  const __m512 d2 = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                                  _mm512_mul_ps(dz, dz));
  unsigned hits = _mm512_mask_cmp_ps_mask(valid, d2, _mm512_set1_ps(buf.worst()), _CMP_LE_OQ);
  if (hits == 0) return;
  alignas(64) float d[16];
  _mm512_store_ps(d, d2);
  while (hits != 0) {
    const int l = __builtin_ctz(hits);
    hits &= hits - 1;
    if (d[l] <= buf.worst()) buf.insert(d[l], order_[b + static_cast<std::size_t>(l)]);
  }
}
#else
void KdTree::scan_leaf(const Node& leaf, const float* q, SortedBuffer& buf) const {
  for (int t = leaf.begin; t < leaf.end; ++t) {
    const auto u = static_cast<std::size_t>(t);
    const float dx = q[0] - tx_[u];
    const float dy = q[1] - ty_[u];
    const float dz = q[2] - tz_[u];
    const float d2 = (dx * dx + dy * dy) + dz * dz;
    if (d2 <= buf.worst()) buf.insert(d2, order_[u]);
  }
}
#endif

void KdTree::search(const float* q, SortedBuffer& buf) const {
  // Depth-first, nearer child first, with an explicit stack of (node, bound); the depth of a
  // median-split tree is log2(n / kLeafSize) + 1, so 64 entries cover any int-sized set.
  struct Entry {
    int node;
    float bound;
  };
  Entry stack[64];
  int top = 0;
  stack[top++] = {0, box_bound(nodes_[0].lo, nodes_[0].hi, q)};
  while (top > 0) {
    const Entry e = stack[--top];
    if (e.bound > buf.worst()) continue;
    const Node& node = nodes_[static_cast<std::size_t>(e.node)];
    if (node.left < 0) {
      scan_leaf(node, q, buf);
      continue;
    }
    const Node& left = nodes_[static_cast<std::size_t>(node.left)];
    const Node& right = nodes_[static_cast<std::size_t>(node.right)];
    const float bl = box_bound(left.lo, left.hi, q);
    const float br = box_bound(right.lo, right.hi, q);
    // Push the farther child first so the nearer one is searched first.
    if (bl <= br) {
      stack[top++] = {node.right, br};
      stack[top++] = {node.left, bl};
    } else {
      stack[top++] = {node.left, bl};
      stack[top++] = {node.right, br};
    }
  }
}

}  // namespace dslo::kernels::detail
