#include "preprocess/outlier_removal.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <tuple>

#include "spatial/point_kdtree.h"
#include "spatial/sparse_grid.h"

namespace deltavol::preprocess {

double MedianSpacing(std::span<const Vec3> points, size_t samples) {
  if (points.size() < 2) return 0;
  return std::sqrt(spatial::NeighbourSquaredDistanceQuantile(points, 1, 0.5, samples));
}

double MedianAreaSpacing(std::span<const Vec3> points, size_t k, size_t samples) {
  return AreaSpacingQuantile(points, 0.5, k, samples);
}

double AreaSpacingQuantile(std::span<const Vec3> points, double quantile, size_t k,
                           size_t samples) {
  if (k == 0 || points.size() <= k || !(quantile >= 0 && quantile <= 1)) return 0;
  const double d2 = spatial::NeighbourSquaredDistanceQuantile(points, k, quantile, samples);
  return std::sqrt(M_PI * d2 / static_cast<double>(k));
}

namespace {

// Whether the point in `slot` lies inside a scan line: of its neighbours within sqrt(line_r2)
// (twice the outlier radius: a station's spacing along a line can exceed the radius where
// stations overlap) two lie on each side of it, in line with it within ~18 degrees (three or four
// outliers in a row within that distance are rare; two happened; an outlier hovering over a
// surface sees it at more than 18 degrees below in every direction unless it lies within the
// radius, where the count keeps it anyway); the kMax nearest neighbours are looked at (so the
// answer does not depend on the grid). Cells of the grid are at least half that distance, so
// the neighbours lie in the 5 x 5 x 5 cells around the point's cell: `columns`
// (SparseGrid::Columns with reach 2).
bool InAScanLine(const spatial::SparseGrid& grid, size_t slot,
                 std::span<const std::pair<uint32_t, uint32_t>> columns, double line_r2) {
  constexpr size_t kMax = 64;
  // (squared distance, input index, offset): the kMax nearest are looked at, whatever the grid.
  std::vector<std::tuple<double, uint32_t, Vec3>> near;
  const Vec3& p = grid.point(slot);
  for (const auto& [begin, end] : columns) {
    for (size_t s = begin; s < end; ++s) {
      const Vec3 q = grid.point(s) - p;
      const double d2 = q.squaredNorm();
      if (s != slot && d2 < line_r2) near.emplace_back(d2, grid.index(s), q);
    }
  }
  auto closer = [](const auto& a, const auto& b) {
    return std::get<0>(a) != std::get<0>(b) ? std::get<0>(a) < std::get<0>(b)
                                            : std::get<1>(a) < std::get<1>(b);
  };
  if (near.size() > kMax) {
    std::nth_element(near.begin(), near.begin() + kMax, near.end(), closer);
    near.resize(kMax);
  }
  std::sort(near.begin(), near.end(), closer);
  const size_t n = near.size();
  Vec3 d[kMax];
  for (size_t k = 0; k < n; ++k) d[k] = std::get<2>(near[k]);
  for (size_t a = 0; a < n; ++a) {
    const Vec3 u = d[a].normalized();
    int ahead = 0, behind = 0;
    for (size_t b = 0; b < n; ++b) {
      const double c = u.dot(d[b]) / d[b].norm();
      ahead += c > 0.95;
      behind += c < -0.95;
    }
    if (ahead >= 2 && behind >= 2) return true;
  }
  return false;
}

}  // namespace

StatusOr<RadiusOutlierResult> RemoveRadiusOutliers(std::span<const Vec3> points,
                                                   const RadiusOutlierSettings& settings) {
  if (!(settings.radius_mm >= 0)) return InvalidArgumentError("outlier radius_mm must be >= 0");
  if (settings.min_neighbors < 1) return InvalidArgumentError("outlier min_neighbors must be >= 1");
  if (!(settings.spacing_factor > 0)) {
    return InvalidArgumentError("outlier spacing_factor must be > 0");
  }
  RadiusOutlierResult r;
  r.keep.assign(points.size(), 1);
  if (!settings.enabled || points.empty()) return r;
  std::optional<spatial::SparseGrid> grid;
  if (settings.radius_mm > 0) {
    r.radius_mm = settings.radius_mm;
  } else {
    // One grid for both steps where it can: its cell is a guess of the radius (spacing_factor x
    // twice the surface spacing guess), the median spacing (MedianSpacing's samples) is found in
    // it, and the counts below use it when the radius comes out between half the cell and the
    // cell. Otherwise MedianSpacing and a grid of the radius: the same values.
    constexpr size_t kSamples = 20000;
    const double guess =
        settings.spacing_factor * 2 * spatial::SurfaceSpacingGuess(points, kSamples);
    double d2 = std::numeric_limits<double>::infinity();
    if (guess > 0 && std::isfinite(guess)) {
      DELTAVOL_ASSIGN_OR_RETURN(grid, spatial::SparseGrid::Build(points, guess));
      d2 = spatial::NeighbourSquaredDistanceQuantile(*grid, points, 1, 0.5, kSamples);
    }
    r.median_spacing_mm = std::isfinite(d2) ? std::sqrt(d2) : MedianSpacing(points, kSamples);
    r.radius_mm = settings.spacing_factor * r.median_spacing_mm;
  }
  if (!(r.radius_mm > 0)) return r;  // all points coincide: nothing is isolated
  // Cells of at least the radius (at most twice): a point's neighbours lie in the 27 cells
  // around its own.
  if (!grid || grid->cell() < r.radius_mm || grid->cell() > 2 * r.radius_mm) {
    DELTAVOL_ASSIGN_OR_RETURN(grid, spatial::SparseGrid::Build(points, r.radius_mm));
  }
  const double r2 = r.radius_mm * r.radius_mm;
  const size_t need = static_cast<size_t>(settings.min_neighbors);
  // One task per block of cells; a cell's columns of neighbour cells are found once, when the
  // first of its points needs them, by walkers that move forward with the cells.
  const spatial::SparseGrid& g = *grid;
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, g.cells(), 256), [&](const tbb::blocked_range<size_t>& cells) {
        spatial::SparseGrid::ColumnWalker near_walker(g, 1), line_walker(g, 2);
        for (size_t c = cells.begin(); c < cells.end(); ++c) {
          std::pair<uint32_t, uint32_t> near[9], line[25];
          int n_near = -1, n_line = -1;
          const size_t begin = g.CellBegin(c), end = g.CellEnd(c);
          for (size_t e = begin; e < end; ++e) {
            // The point's own cell first: most neighbours are there, so the count stops early.
            size_t found = 0;
            for (size_t f = begin; f < end && found < need; ++f) {
              found += f != e && (g.point(f) - g.point(e)).squaredNorm() < r2;
            }
            if (found < need && n_near < 0) n_near = near_walker.Columns(c, near);
            for (int k = 0; k < n_near && found < need; ++k) {
              for (size_t f = near[k].first; f < near[k].second && found < need; ++f) {
                found += (f < begin || f >= end) && (g.point(f) - g.point(e)).squaredNorm() < r2;
              }
            }
            bool keep = found >= need;
            if (!keep && settings.keep_scan_lines) {
              if (n_line < 0) n_line = line_walker.Columns(c, line);
              keep = InAScanLine(g, e, {line, static_cast<size_t>(n_line)}, 4 * r2);
            }
            r.keep[g.index(e)] = keep;
          }
        }
      });
  for (uint8_t k : r.keep) r.removed += k == 0;
  return r;
}

}  // namespace deltavol::preprocess

namespace deltavol::preprocess {

StatusOr<StatisticalOutlierResult> RemoveStatisticalOutliers(std::span<const Vec3> points,
                                                             const StatisticalOutlierSettings& s) {
  if (s.k < 1 || s.k > 1000)
    return InvalidArgumentError("statistical outlier k must be in [1, 1000]");
  if (!(s.std_ratio > 0)) return InvalidArgumentError("statistical outlier std_ratio must be > 0");
  StatisticalOutlierResult r;
  r.keep.assign(points.size(), 1);
  if (!s.enabled || points.size() <= static_cast<size_t>(s.k)) return r;
  const spatial::PointKdTree tree(points);
  std::vector<double> mean_d(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    std::vector<int32_t> idx(s.k + 1);
    std::vector<double> d2(s.k + 1);
    const size_t n = tree.Nearest(points[i], s.k + 1, idx.data(), d2.data());
    double sum = 0;
    for (size_t j = 1; j < n; ++j) sum += std::sqrt(d2[j]);  // [0] is the point itself
    mean_d[i] = n > 1 ? sum / static_cast<double>(n - 1) : 0;
  });
  double sum = 0, sum2 = 0;
  for (double d : mean_d) {
    sum += d;
    sum2 += d * d;
  }
  const double n = static_cast<double>(points.size());
  r.mean_distance_mm = sum / n;
  r.stddev_mm = std::sqrt(std::max(0.0, sum2 / n - r.mean_distance_mm * r.mean_distance_mm));
  r.cutoff_mm = r.mean_distance_mm + s.std_ratio * r.stddev_mm;
  for (size_t i = 0; i < points.size(); ++i) {
    r.keep[i] = mean_d[i] <= r.cutoff_mm;
    r.removed += !r.keep[i];
  }
  return r;
}

StatusOr<std::vector<Vec3>> VoxelDownsample(std::span<const Vec3> points, double voxel_mm) {
  if (!(voxel_mm > 0)) return InvalidArgumentError("voxel size must be > 0");
  const Aabb box = ComputeAabb(points);
  if (box.empty()) return std::vector<Vec3>();
  struct Keyed {
    std::array<int64_t, 3> key;
    uint32_t index;
  };
  std::vector<Keyed> keys(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    const Vec3 q = (points[i] - box.min) / voxel_mm;
    keys[i] = {
        {static_cast<int64_t>(q.x()), static_cast<int64_t>(q.y()), static_cast<int64_t>(q.z())},
        static_cast<uint32_t>(i)};
  });
  std::sort(keys.begin(), keys.end(), [](const Keyed& a, const Keyed& b) {
    return a.key != b.key ? a.key < b.key : a.index < b.index;
  });
  std::vector<Vec3> out;
  for (size_t i = 0; i < keys.size();) {
    size_t j = i;
    Vec3 sum = Vec3::Zero();
    while (j < keys.size() && keys[j].key == keys[i].key) sum += points[keys[j++].index];
    out.push_back(sum / static_cast<double>(j - i));
    i = j;
  }
  return out;
}

}  // namespace deltavol::preprocess
