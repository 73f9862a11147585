// PointGrid: a uniform grid over a point set for fixed-radius neighbourhoods (cell = the radius
// the caller will search with, so a query visits at most 27 cells). Cells are stored as CSR
// (cell_start, point ids in ascending order within a cell), so every visit order is
// deterministic. Thread-safe for queries. Units: mm, any frame.
#pragma once

#include <cmath>
#include <cstdint>
#include <span>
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

  // Calls fn(index, squared_distance) for every point within `radius` (<= cell) of q, cell by
  // cell in a fixed order.
  template <typename Fn>
  void ForEachWithin(const Vec3& q, double radius, Fn&& fn) const {
    const double r2 = radius * radius;
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::max(0, static_cast<int>(std::floor((q[a] - radius - origin_[a]) / cell_)));
      hi[a] = std::min(dims_[a] - 1, static_cast<int>(std::floor((q[a] + radius - origin_[a]) / cell_)));
      if (lo[a] > hi[a]) return;
    }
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

  double cell() const { return cell_; }
  size_t size() const { return points_.size(); }

 private:
  std::span<const Vec3> points_;
  Vec3 origin_ = Vec3::Zero();
  double cell_ = 1;
  int dims_[3] = {1, 1, 1};
  std::vector<uint32_t> start_;  // #cells + 1
  std::vector<uint32_t> ids_;    // #points
};

}  // namespace deltavol::spatial
