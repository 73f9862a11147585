// Disjoint sets over 0..n-1 (path halving). The root of a set is always its lowest element, so
// labels derived from roots do not depend on the order of the unions.
#pragma once

#include <numeric>
#include <utility>
#include <vector>

namespace deltavol {

template <typename Index>
class UnionFind {
 public:
  explicit UnionFind(size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), Index{0}); }

  Index Find(Index x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }
  // Joins the sets of a and b; true when they were apart.
  bool Union(Index a, Index b) {
    a = Find(a), b = Find(b);
    if (a == b) return false;
    if (a > b) std::swap(a, b);
    parent_[b] = a;
    return true;
  }
  // x is the root (the lowest element) of its set.
  bool IsRoot(Index x) const { return parent_[x] == x; }

 private:
  std::vector<Index> parent_;
};

}  // namespace deltavol
