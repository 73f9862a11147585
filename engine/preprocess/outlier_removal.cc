#include "preprocess/outlier_removal.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <tbb/parallel_for.h>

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
  r.median_spacing_mm = MedianSpacing(points);
  r.radius_mm = settings.radius_mm > 0 ? settings.radius_mm
                                       : settings.spacing_factor * r.median_spacing_mm;
  if (!(r.radius_mm > 0)) return r;  // all points coincide: nothing is isolated
  const spatial::PointKdTree tree(points);
  // The point itself is inside its own radius: stop at min_neighbors + 1.
  const size_t need = static_cast<size_t>(settings.min_neighbors) + 1;
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    r.keep[i] = tree.CountWithin(points[i], r.radius_mm, need) >= need ? 1 : 0;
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
