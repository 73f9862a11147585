#include "spatial/point_grid.h"

#include <algorithm>
#include <string>

namespace deltavol::spatial {

StatusOr<PointGrid> PointGrid::BuildForRadius(std::span<const Vec3> points, double radius) {
  if (!(radius > 0) || !std::isfinite(radius)) {
    return InvalidArgumentError("point grid: the radius must be positive");
  }
  const uint64_t budget = std::max<uint64_t>(1024, 2 * static_cast<uint64_t>(points.size()));
  const Aabb box = ComputeAabb(points);
  double cell = radius;
  for (int attempt = 0; attempt < 64 && !box.empty(); ++attempt) {
    double cells = 1;
    for (int a = 0; a < 3; ++a) cells *= std::floor((box.max[a] - box.min[a]) / cell) + 1;
    if (cells <= static_cast<double>(budget)) break;
    cell *= std::max(1.01, std::cbrt(cells / static_cast<double>(budget)));
  }
  return Build(points, cell, budget);
}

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
      return ResourceExhaustedError("point grid: " + std::to_string(cells) + "+ cells of " +
                                    std::to_string(cell) + " mm exceed the limit of " +
                                    std::to_string(max_cells));
    }
  }
  std::vector<uint32_t> cell_of(points.size());
  g.start_.assign(cells + 1, 0);
  for (size_t i = 0; i < points.size(); ++i) {
    int c[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = std::clamp(static_cast<int>((points[i][a] - g.origin_[a]) / cell), 0, g.dims_[a] - 1);
    }
    cell_of[i] = static_cast<uint32_t>(
        (static_cast<uint64_t>(c[2]) * g.dims_[1] + c[1]) * g.dims_[0] + c[0]);
    ++g.start_[cell_of[i] + 1];
  }
  for (uint64_t c = 0; c < cells; ++c) g.start_[c + 1] += g.start_[c];
  g.ids_.resize(points.size());
  std::vector<uint32_t> fill(g.start_.begin(), g.start_.end() - 1);
  for (size_t i = 0; i < points.size(); ++i) g.ids_[fill[cell_of[i]]++] = static_cast<uint32_t>(i);
  return g;
}

bool PointGrid::Shells(const Vec3& q, size_t k, double max_radius, double radius, size_t min_within,
                       std::vector<std::pair<double, uint32_t>>* out) const {
  std::vector<std::pair<double, uint32_t>>& cand = *out;
  cand.clear();
  if (points_.empty() || !(max_radius > 0)) return false;
  int c[3];
  double edge = cell_;  // q's distance to the nearest face of its cell
  for (int a = 0; a < 3; ++a) {
    const double u = (q[a] - origin_[a]) / cell_, f = std::floor(u);
    c[a] = static_cast<int>(std::clamp(f, -1e9, 1e9));
    edge = std::min({edge, (u - f) * cell_, (1 - (u - f)) * cell_});
  }
  const double max_r2 = std::max(max_radius, radius) * std::max(max_radius, radius);
  auto row = [&](int y, int z, int x0, int x1) {  // cells x0..x1 of row (y, z), clipped
    if (y < 0 || z < 0 || y >= dims_[1] || z >= dims_[2]) return;
    x0 = std::max(x0, 0), x1 = std::min(x1, dims_[0] - 1);
    if (x0 > x1) return;
    const int64_t base = (static_cast<int64_t>(z) * dims_[1] + y) * dims_[0];
    for (uint32_t j = start_[base + x0]; j < start_[base + x1 + 1]; ++j) {
      const uint32_t i = ids_[j];
      const double d2 = (points_[i] - q).squaredNorm();
      if (d2 <= max_r2) cand.emplace_back(d2, i);
    }
  };
  // The ball must reach the grid's box; no shell beyond the grid's far side is needed.
  int lo[3], hi[3];
  if (!CellsAround(q, std::max(max_radius, radius), lo, hi)) return false;
  int max_ring = 0;
  for (int a = 0; a < 3; ++a) max_ring = std::max({max_ring, c[a] - lo[a], hi[a] - c[a]});
  // After this shell every cell the radius ball touches has been visited.
  const int within_ring = radius > 0 ? static_cast<int>(std::ceil(radius / cell_)) : -1;
  for (int r = 0; r <= max_ring; ++r) {
    // The shell of cells at Chebyshev distance r from q's cell.
    for (int dz = -r; dz <= r; ++dz) {
      for (int dy = -r; dy <= r; ++dy) {
        if (std::abs(dz) == r || std::abs(dy) == r) {
          row(c[1] + dy, c[2] + dz, c[0] - r, c[0] + r);
        } else {
          row(c[1] + dy, c[2] + dz, c[0] - r, c[0] - r);
          row(c[1] + dy, c[2] + dz, c[0] + r, c[0] + r);
        }
      }
    }
    if (r == within_ring || (r == max_ring && within_ring > max_ring)) {
      size_t within = 0;
      for (const auto& e : cand) within += e.first <= radius * radius;
      if (within >= min_within) {
        const double r2 = radius * radius;
        cand.erase(
            std::remove_if(cand.begin(), cand.end(), [r2](const auto& e) { return e.first > r2; }),
            cand.end());
        return true;
      }
    }
    // Every point of the next shell lies farther from q than the faces of the shells visited:
    // done once k candidates lie within that (and the radius ball has been visited).
    const double next = r * cell_ + edge, next2 = next * next;
    if (cand.size() >= k && r >= within_ring) {
      size_t inside = 0;
      for (const auto& e : cand) inside += e.first <= next2;
      if (inside >= k) break;
    }
    if (next > max_radius && r >= within_ring) break;
  }
  // The k nearest within max_radius, nearest first.
  cand.erase(std::remove_if(cand.begin(), cand.end(),
                            [&](const auto& e) { return e.first > max_radius * max_radius; }),
             cand.end());
  const size_t n = std::min(k, cand.size());
  std::partial_sort(cand.begin(), cand.begin() + n, cand.end());
  cand.resize(n);
  return false;
}

size_t PointGrid::Nearest(const Vec3& q, size_t k, double max_radius, int32_t* indices,
                          double* squared_distances) const {
  if (k == 0) return 0;
  std::vector<std::pair<double, uint32_t>>& cand = scratch_();
  Shells(q, k, max_radius, 0, 0, &cand);
  for (size_t j = 0; j < cand.size(); ++j) {
    indices[j] = static_cast<int32_t>(cand[j].second);
    squared_distances[j] = cand[j].first;
  }
  return cand.size();
}

bool PointGrid::WithinOrNearest(const Vec3& q, double radius, size_t min_within, size_t k,
                                double max_radius,
                                std::vector<std::pair<double, uint32_t>>* out) const {
  return Shells(q, k, max_radius, radius, min_within, out);
}

std::vector<std::pair<double, uint32_t>>& PointGrid::scratch_() {
  thread_local std::vector<std::pair<double, uint32_t>> v;
  return v;
}

StatusOr<std::vector<uint32_t>> PointClusters(std::span<const Vec3> points, double link) {
  DELTAVOL_ASSIGN_OR_RETURN(auto grid, PointGrid::BuildForRadius(points, link));
  constexpr uint32_t kNone = UINT32_MAX;
  std::vector<uint32_t> id(points.size(), kNone), stack;
  uint32_t next = 0;
  for (size_t seed = 0; seed < points.size(); ++seed) {
    if (id[seed] != kNone) continue;
    id[seed] = next;
    stack.assign(1, static_cast<uint32_t>(seed));
    while (!stack.empty()) {
      const uint32_t i = stack.back();
      stack.pop_back();
      grid.ForEachWithin(points[i], link, [&](uint32_t j, double) {
        if (id[j] == kNone) id[j] = next, stack.push_back(j);
      });
    }
    ++next;
  }
  return id;
}

}  // namespace deltavol::spatial
