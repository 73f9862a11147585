// PointGrid: a uniform grid over a point set for fixed-radius neighbourhoods (cell = the radius
// the caller will search with, so a query visits at most 27 cells). Cells are stored as CSR
// (cell_start, point ids in ascending order within a cell), so every visit order is
// deterministic. Thread-safe for queries. Units: mm, any frame.
#pragma once

#include <cmath>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::spatial {

class PointGrid {
 public:
  // RESOURCE_EXHAUSTED when the grid would have more than max_cells cells (a cell far smaller
  // than the points' extent); INVALID_ARGUMENT for cell <= 0. `points` must outlive the grid.
  static StatusOr<PointGrid> Build(std::span<const Vec3> points, double cell,
                                   uint64_t max_cells = 64'000'000);
  // For ForEachWithin(q, radius) over points that may be sparse in a large box (noise dips over
  // a whole part): cell = radius, grown until the grid has at most 2 cells per point (so its
  // memory follows the points, not the box); a larger cell only makes queries scan more points.
  // INVALID_ARGUMENT for radius <= 0.
  static StatusOr<PointGrid> BuildForRadius(std::span<const Vec3> points, double radius);

  // Calls fn(index, squared_distance) for every point within `radius` of q, cell by cell in a
  // fixed order (a radius above the cell visits more cells).
  template <typename Fn>
  void ForEachWithin(const Vec3& q, double radius, Fn&& fn) const {
    const double r2 = radius * radius;
    int lo[3], hi[3];
    if (!CellsAround(q, radius, lo, hi)) return;
    for (int z = lo[2]; z <= hi[2]; ++z) {
      for (int y = lo[1]; y <= hi[1]; ++y) {
        const int64_t row = (static_cast<int64_t>(z) * dims_[1] + y) * dims_[0];
        for (uint32_t k = start_[row + lo[0]]; k < start_[row + hi[0] + 1]; ++k) {
          const uint32_t i = ids_[k];
          const double d2 = (points_[i] - q).squaredNorm();
          if (d2 <= r2) fn(i, d2);
        }
      }
    }
  }

  // Up to k nearest points to q within max_radius, nearest first (ties: the lower index); returns
  // how many. Exact: the cells are visited in growing shells around q's cell until the k-th
  // distance lies inside the next shell (where the points are sparse, a few shells of cells
  // stand in for a k-d tree).
  size_t Nearest(const Vec3& q, size_t k, double max_radius, int32_t* indices,
                 double* squared_distances) const;

  // The points within `radius` of q as (squared distance, index), in the grid's visiting order,
  // if at least min_within lie there (returns true); else the k nearest within max_radius,
  // nearest first (returns false). One pass over the shells of cells: the radius ball's cells
  // are not visited twice when the fallback is needed.
  bool WithinOrNearest(const Vec3& q, double radius, size_t min_within, size_t k, double max_radius,
                       std::vector<std::pair<double, uint32_t>>* out) const;

  // Whether any point lies within `radius` of q (stops at the first).
  bool AnyWithin(const Vec3& q, double radius) const {
    const double r2 = radius * radius;
    int lo[3], hi[3];
    if (!CellsAround(q, radius, lo, hi)) return false;
    for (int z = lo[2]; z <= hi[2]; ++z) {
      for (int y = lo[1]; y <= hi[1]; ++y) {
        const int64_t row = (static_cast<int64_t>(z) * dims_[1] + y) * dims_[0];
        for (uint32_t k = start_[row + lo[0]]; k < start_[row + hi[0] + 1]; ++k) {
          if ((points_[ids_[k]] - q).squaredNorm() <= r2) return true;
        }
      }
    }
    return false;
  }

  double cell() const { return cell_; }
  size_t size() const { return points_.size(); }
  // Cells, x fastest: dims, and the ids of the points in cell (x, y, z), ascending.
  const int* dims() const { return dims_; }
  const Vec3& origin() const {
    return origin_;
  }  // cell (x, y, z) starts at origin + cell (x, y, z)
  std::span<const uint32_t> CellPoints(int x, int y, int z) const {
    const int64_t c = (static_cast<int64_t>(z) * dims_[1] + y) * dims_[0] + x;
    return {ids_.data() + start_[c], ids_.data() + start_[c + 1]};
  }
  // Calls fn(index) for the points of every cell within `reach` cells of cell (x, y, z) on each
  // axis, in the same fixed order as ForEachWithin.
  template <typename Fn>
  void ForEachInBlock(int x, int y, int z, int reach, Fn&& fn) const {
    const int lo[3] = {std::max(0, x - reach), std::max(0, y - reach), std::max(0, z - reach)};
    const int hi[3] = {std::min(dims_[0] - 1, x + reach), std::min(dims_[1] - 1, y + reach),
                       std::min(dims_[2] - 1, z + reach)};
    for (int zz = lo[2]; zz <= hi[2]; ++zz) {
      for (int yy = lo[1]; yy <= hi[1]; ++yy) {
        const int64_t row = (static_cast<int64_t>(zz) * dims_[1] + yy) * dims_[0];
        for (uint32_t k = start_[row + lo[0]]; k < start_[row + hi[0] + 1]; ++k) fn(ids_[k]);
      }
    }
  }

 private:
  static std::vector<std::pair<double, uint32_t>>& scratch_();  // per thread, for Nearest
  // Nearest and WithinOrNearest (radius 0: the k nearest only); *out as they describe.
  bool Shells(const Vec3& q, size_t k, double max_radius, double radius, size_t min_within,
              std::vector<std::pair<double, uint32_t>>* out) const;
  // The cells [lo, hi] that a ball around q touches; false when it misses the grid.
  bool CellsAround(const Vec3& q, double radius, int* lo, int* hi) const {
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::max(0, static_cast<int>(std::floor((q[a] - radius - origin_[a]) / cell_)));
      hi[a] = std::min(dims_[a] - 1,
                       static_cast<int>(std::floor((q[a] + radius - origin_[a]) / cell_)));
      if (lo[a] > hi[a]) return false;
    }
    return true;
  }

  std::span<const Vec3> points_;
  Vec3 origin_ = Vec3::Zero();
  double cell_ = 1;
  int dims_[3] = {1, 1, 1};
  std::vector<uint32_t> start_;  // #cells + 1
  std::vector<uint32_t> ids_;    // #points
};

// Connected components of `points` with edges between points at most `link` apart: a cluster id
// per point, numbered in the order of each cluster's first point. RESOURCE_EXHAUSTED / INVALID_
// ARGUMENT from the grid (PointGrid::BuildForRadius).
StatusOr<std::vector<uint32_t>> PointClusters(std::span<const Vec3> points, double link);

}  // namespace deltavol::spatial
