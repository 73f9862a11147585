#include "preprocess/outlier_removal.h"

#include <algorithm>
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
