#include "preprocess/outlier_removal.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include "spatial/point_kdtree.h"

namespace deltavol::preprocess {

double MedianSpacing(std::span<const Vec3> points, size_t samples) {
  if (points.size() < 2) return 0;
  const spatial::PointKdTree tree(points);
  const size_t stride = std::max<size_t>(1, points.size() / std::max<size_t>(samples, 1));
  std::vector<double> d((points.size() + stride - 1) / stride);
  tbb::parallel_for(size_t(0), d.size(), [&](size_t k) {
    int32_t idx[2];
    double d2[2];
    const size_t n = tree.Nearest(points[k * stride], 2, idx, d2);
    d[k] = n == 2 ? std::sqrt(d2[1]) : 0.0;  // [0] is the point itself
  });
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return d[d.size() / 2];
}

double MedianAreaSpacing(std::span<const Vec3> points, size_t k, size_t samples) {
  return AreaSpacingQuantile(points, 0.5, k, samples);
}

double AreaSpacingQuantile(std::span<const Vec3> points, double quantile, size_t k,
                           size_t samples) {
  if (k == 0 || points.size() <= k || !(quantile >= 0 && quantile <= 1)) return 0;
  const spatial::PointKdTree tree(points);
  const size_t stride = std::max<size_t>(1, points.size() / std::max<size_t>(samples, 1));
  std::vector<double> d((points.size() + stride - 1) / stride);
  tbb::parallel_for(size_t(0), d.size(), [&](size_t j) {
    std::vector<int32_t> idx(k + 1);
    std::vector<double> d2(k + 1);
    const size_t n = tree.Nearest(points[j * stride], k + 1, idx.data(), d2.data());
    d[j] = n == k + 1 ? std::sqrt(M_PI * d2[k] / static_cast<double>(k)) : 0.0;
  });
  const size_t q = std::min(d.size() - 1, static_cast<size_t>(quantile * d.size()));
  std::nth_element(d.begin(), d.begin() + q, d.end());
  return d[q];
}

namespace {

// Points bucketed in a uniform grid of cubic cells of side `cell` (sorted by cell key).
struct CellGrid {
  struct Entry {
    uint64_t key;
    uint32_t index;
    bool operator<(const Entry& o) const { return key != o.key ? key < o.key : index < o.index; }
  };
  std::vector<Entry> entries;
  Vec3 origin;
  double cell = 1;

  static uint64_t Pack(int64_t x, int64_t y, int64_t z) {
    return (static_cast<uint64_t>(x) << 42) | (static_cast<uint64_t>(y) << 21) | static_cast<uint64_t>(z);
  }
  // [begin, end) of the cell, or an empty range.
  std::pair<size_t, size_t> Range(uint64_t key) const {
    auto lo = std::lower_bound(entries.begin(), entries.end(), Entry{key, 0});
    auto hi = lo;
    while (hi != entries.end() && hi->key == key) ++hi;
    return {static_cast<size_t>(lo - entries.begin()), static_cast<size_t>(hi - entries.begin())};
  }
};

}  // namespace

namespace {

}  // namespace

namespace {

// Whether point i lies inside a scan line: of its neighbours within sqrt(line_r2) (twice the
// outlier radius: a station's spacing along a line can exceed the radius where stations overlap)
// two lie on each side of it, in line with it within ~18 degrees (three or four outliers in a
// row within that distance are rare; two happened; an outlier hovering over a surface sees it
// at more than 18 degrees below in every direction unless it lies within the radius, where the
// count keeps it anyway); the first kMax neighbours found are looked at. Cells of the grid are half that distance, so the neighbours lie in
// the 5 x 5 x 5 cells around the point's (cx, cy, cz).
bool InAScanLine(const CellGrid& grid, std::span<const Vec3> points, uint32_t i, int64_t cx,
                 int64_t cy, int64_t cz, double line_r2) {
  constexpr size_t kMax = 64;
  Vec3 d[kMax];
  size_t n = 0;
  for (int dx = -2; dx <= 2 && n < kMax; ++dx) {
    for (int dy = -2; dy <= 2 && n < kMax; ++dy) {
      for (int dz = -2; dz <= 2 && n < kMax; ++dz) {
        if (cx + dx < 0 || cy + dy < 0 || cz + dz < 0) continue;
        const auto range = grid.Range(CellGrid::Pack(cx + dx, cy + dy, cz + dz));
        for (size_t f = range.first; f < range.second && n < kMax; ++f) {
          const uint32_t j = grid.entries[f].index;
          const Vec3 q = points[j] - points[i];
          if (j != i && q.squaredNorm() < line_r2) d[n++] = q;
        }
      }
    }
  }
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
  if (settings.radius_mm > 0) {
    r.radius_mm = settings.radius_mm;
  } else {
    r.median_spacing_mm = MedianSpacing(points);
    r.radius_mm = settings.spacing_factor * r.median_spacing_mm;
  }
  if (!(r.radius_mm > 0)) return r;  // all points coincide: nothing is isolated
  // Uniform grid with cells of the radius: neighbours lie in the 27 cells around a point's.
  // Cell coordinates need 21 bits per axis; a coarser grid (larger cells) stays exact.
  const Aabb box = ComputeAabb(points);
  CellGrid grid;
  grid.origin = box.min;
  grid.cell = std::max(r.radius_mm, box.extent().maxCoeff() / double((1 << 21) - 3));
  grid.entries.resize(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    const Vec3 q = (points[i] - grid.origin) / grid.cell;
    grid.entries[i] = {CellGrid::Pack(int64_t(q.x()) + 1, int64_t(q.y()) + 1, int64_t(q.z()) + 1),
                       static_cast<uint32_t>(i)};
  });
  tbb::parallel_sort(grid.entries.begin(), grid.entries.end());
  // Cell starts, then one task per block of cells: 27 range look-ups per cell, shared by its points.
  std::vector<size_t> starts;
  for (size_t i = 0; i < grid.entries.size(); ++i) {
    if (i == 0 || grid.entries[i].key != grid.entries[i - 1].key) starts.push_back(i);
  }
  starts.push_back(grid.entries.size());
  const double r2 = r.radius_mm * r.radius_mm;
  const size_t need = static_cast<size_t>(settings.min_neighbors);
  const uint64_t mask = (1u << 21) - 1;
  tbb::parallel_for(size_t(0), starts.size() - 1, [&](size_t c) {
    const uint64_t key = grid.entries[starts[c]].key;
    const int64_t cx = key >> 42, cy = (key >> 21) & mask, cz = key & mask;
    // The point's own cell first: most neighbours are there, so the count stops early.
    std::pair<size_t, size_t> ranges[27] = {{starts[c], starts[c + 1]}};
    int nr = 1;
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dz = -1; dz <= 1; ++dz) {
          if (dx == 0 && dy == 0 && dz == 0) continue;
          const auto range = grid.Range(CellGrid::Pack(cx + dx, cy + dy, cz + dz));
          if (range.first < range.second) ranges[nr++] = range;
        }
      }
    }
    for (size_t e = starts[c]; e < starts[c + 1]; ++e) {
      const uint32_t i = grid.entries[e].index;
      size_t found = 0;
      for (int k = 0; k < nr && found < need; ++k) {
        for (size_t f = ranges[k].first; f < ranges[k].second && found < need; ++f) {
          const uint32_t j = grid.entries[f].index;
          found += j != i && (points[j] - points[i]).squaredNorm() < r2;
        }
      }
      r.keep[i] = found >= need ||
                  (settings.keep_scan_lines && InAScanLine(grid, points, i, cx, cy, cz, 4 * r2));
    }
  });
  for (uint8_t k : r.keep) r.removed += k == 0;
  return r;
}

}  // namespace deltavol::preprocess

namespace deltavol::preprocess {

StatusOr<StatisticalOutlierResult> RemoveStatisticalOutliers(
    std::span<const Vec3> points, const StatisticalOutlierSettings& s) {
  if (s.k < 1 || s.k > 1000) return InvalidArgumentError("statistical outlier k must be in [1, 1000]");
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
    keys[i] = {{static_cast<int64_t>(q.x()), static_cast<int64_t>(q.y()), static_cast<int64_t>(q.z())},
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
