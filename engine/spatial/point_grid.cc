#include "spatial/point_grid.h"

#include <algorithm>
#include <string>

namespace deltavol::spatial {

StatusOr<PointGrid> PointGrid::Build(std::span<const Vec3> points, double cell,
                                     uint64_t max_cells) {
  if (!(cell > 0) || !std::isfinite(cell)) {
    return InvalidArgumentError("point grid: the cell size must be positive");
  }
  if (points.size() >= UINT32_MAX) return ResourceExhaustedError("point grid: too many points");
  PointGrid g;
  g.points_ = points;
  g.cell_ = cell;
  const Aabb box = ComputeAabb(points);
  g.origin_ = box.empty() ? Vec3::Zero() : box.min;
  uint64_t cells = 1;
  for (int a = 0; a < 3; ++a) {
    const double n = box.empty() ? 1.0 : std::floor((box.max[a] - box.min[a]) / cell) + 1;
    if (!(n < 2e9)) return ResourceExhaustedError("point grid: too many cells");
    g.dims_[a] = static_cast<int>(n);
    cells *= static_cast<uint64_t>(g.dims_[a]);
    if (cells > max_cells) {
      return ResourceExhaustedError("point grid: " + std::to_string(cells) +
                                    "+ cells of " + std::to_string(cell) +
                                    " mm exceed the limit of " + std::to_string(max_cells));
    }
  }
  std::vector<uint32_t> cell_of(points.size());
  g.start_.assign(cells + 1, 0);
  for (size_t i = 0; i < points.size(); ++i) {
    int c[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = std::clamp(static_cast<int>((points[i][a] - g.origin_[a]) / cell), 0, g.dims_[a] - 1);
    }
    cell_of[i] = static_cast<uint32_t>((static_cast<uint64_t>(c[2]) * g.dims_[1] + c[1]) * g.dims_[0] + c[0]);
    ++g.start_[cell_of[i] + 1];
  }
  for (uint64_t c = 0; c < cells; ++c) g.start_[c + 1] += g.start_[c];
  g.ids_.resize(points.size());
  std::vector<uint32_t> fill(g.start_.begin(), g.start_.end() - 1);
  for (size_t i = 0; i < points.size(); ++i) g.ids_[fill[cell_of[i]]++] = static_cast<uint32_t>(i);
  return g;
}

}  // namespace deltavol::spatial
