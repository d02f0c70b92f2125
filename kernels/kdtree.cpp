// The library's exact KD tree. Compiled with -ffp-contract=off: its bounds and distances are
// the exact float32 formula (see kdtree.hpp for why the pruning is exact).
#include "kernels/kdtree.hpp"

#include <algorithm>
#include <limits>
#include <numeric>

#include "kernels/distance.hpp"

namespace dslo::kernels::detail {

void KdTree::reserve(int max_n) {
  const auto cap = static_cast<std::size_t>(std::max(1, max_n));
  // A tree over n points with leaves of >= kLeafSize/2 points has < 4n / kLeafSize + 1 nodes.
  nodes_.reserve(4 * cap / kLeafSize + 2);
  order_.reserve(cap);
  txyz_.reserve(3 * cap);
}

void KdTree::build(const float* xyz, int n) {
  n_ = n;
  const auto un = static_cast<std::size_t>(n);
  order_.resize(un);
  std::iota(order_.begin(), order_.end(), 0);
  nodes_.clear();
  build_node(0, n, xyz);
  txyz_.resize(3 * un);
  for (std::size_t t = 0; t < un; ++t) {
    const float* p = xyz + 3 * static_cast<std::size_t>(order_[t]);
    std::copy(p, p + 3, &txyz_[3 * t]);
  }
}

int KdTree::build_node(int begin, int end, const float* xyz) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back(Node{});  // within the reserved capacity when reserve() saw n
  Node node{};
  for (int a = 0; a < 3; ++a) {
    node.lo[a] = std::numeric_limits<float>::infinity();
    node.hi[a] = -std::numeric_limits<float>::infinity();
  }
  for (int t = begin; t < end; ++t) {
    const float* p = xyz + 3 * static_cast<std::size_t>(order_[static_cast<std::size_t>(t)]);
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
    Index* first = order_.data();
    std::nth_element(first + begin, first + mid, first + end, [&](Index i, Index j) {
      const float ci = xyz[3 * static_cast<std::size_t>(i) + axis];
      const float cj = xyz[3 * static_cast<std::size_t>(j) + axis];
      return ci < cj || (ci == cj && i < j);
    });
    node.left = build_node(begin, mid, xyz);
    node.right = build_node(mid, end, xyz);
  }
  nodes_[static_cast<std::size_t>(id)] = node;
  return id;
}

float KdTree::box_bound(const Node& node, const float* q) const {
  float e[3];
  for (int a = 0; a < 3; ++a) {
    e[a] = q[a] < node.lo[a] ? node.lo[a] - q[a] : (q[a] > node.hi[a] ? q[a] - node.hi[a] : 0.f);
  }
  return (e[0] * e[0] + e[1] * e[1]) + e[2] * e[2];
}

void KdTree::search(const float* q, SortedBuffer& buf) const {
  // Depth-first, nearer child first, with an explicit stack of (node, bound); the depth of a
  // median-split tree is log2(n / kLeafSize) + 1, so 64 entries cover any int-sized set.
  struct Entry {
    int node;
    float bound;
  };
  Entry stack[64];
  int top = 0;
  stack[top++] = {0, box_bound(nodes_[0], q)};
  while (top > 0) {
    const Entry e = stack[--top];
    if (e.bound > buf.worst()) continue;
    const Node& node = nodes_[static_cast<std::size_t>(e.node)];
    if (node.left < 0) {
      for (int t = node.begin; t < node.end; ++t) {
        const float d2 = squared_distance(q, &txyz_[3 * static_cast<std::size_t>(t)]);
        if (d2 <= buf.worst()) buf.insert(d2, order_[static_cast<std::size_t>(t)]);
      }
      continue;
    }
    const float bl = box_bound(nodes_[static_cast<std::size_t>(node.left)], q);
    const float br = box_bound(nodes_[static_cast<std::size_t>(node.right)], q);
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
