// k-d tree over a point cloud (nanoflann behind a PIMPL): nearest neighbours and radius counts.
// Thread-safe for queries. The points are copied. Units: mm, any frame.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "common/geometry.h"

namespace deltavol::spatial {

class PointKdTree {
 public:
  explicit PointKdTree(std::span<const Vec3> points);
  ~PointKdTree();
  PointKdTree(const PointKdTree&) = delete;
  PointKdTree& operator=(const PointKdTree&) = delete;

  size_t size() const;
  // Index of the nearest point to q (-1 for an empty tree) and its squared distance.
  int32_t Nearest(const Vec3& q, double* squared_distance) const;
  // Up to k nearest points, nearest first; returns how many were found.
  size_t Nearest(const Vec3& q, size_t k, int32_t* indices, double* squared_distances) const;
  // Number of points within `radius` of q (q itself included if it is in the tree), counting
  // stops at `stop_at` (the search ends early).
  size_t CountWithin(const Vec3& q, double radius, size_t stop_at) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::spatial
