// Radius outlier removal (paper Sec. 4.1, PCL's RadiusOutlierRemoval): a point with fewer than
// `min_neighbors` other points within `radius_mm` is removed, unless it lies inside a scan line
// (keep_scan_lines). Parallel (TBB), deterministic.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::preprocess {

struct RadiusOutlierSettings {
  bool enabled = true;
  // Search radius in mm. 0 = automatic: `spacing_factor` x the median nearest-neighbour spacing
  // of the scan (the paper used 1 mm for its ball-valve scan).
  double radius_mm = 0;
  double spacing_factor = 4.0;
  // Minimum number of other points within the radius for a point to be kept.
  int min_neighbors = 4;
  // Also keep a point with fewer when four points within twice the radius lie on a line through
  // it, two on each side: a wall seen at a grazing angle is sampled along scan lines only, about
  // one station's spacing apart along each (up to ~3 x the median spacing where stations overlap)
  // and far apart across them, so its points had 0-3 neighbours within the radius and a pocket's
  // lower walls were removed as outliers. An isolated outlier has none, or none in line.
  bool keep_scan_lines = true;
};

struct RadiusOutlierResult {
  std::vector<uint8_t> keep;  // #P, 1 = inlier
  uint64_t removed = 0;
  double radius_mm = 0;  // radius used
  double median_spacing_mm = 0;
};

// Statistical outlier removal (PCL's StatisticalOutlierRemoval): for every point the mean
// distance d to its k nearest neighbours; points with d > mean(d) + std_ratio * stddev(d) are
// removed. Parallel, deterministic.
struct StatisticalOutlierSettings {
  bool enabled = false;
  int k = 16;
  double std_ratio = 2.0;
};

struct StatisticalOutlierResult {
  std::vector<uint8_t> keep;  // #P, 1 = inlier
  uint64_t removed = 0;
  double mean_distance_mm = 0, stddev_mm = 0, cutoff_mm = 0;
};

StatusOr<StatisticalOutlierResult> RemoveStatisticalOutliers(
    std::span<const Vec3> points, const StatisticalOutlierSettings& settings);

// Centroid of the points in each cubic voxel of side `voxel_mm` (deterministic: voxels in
// lexicographic order of their integer coordinates). INVALID_ARGUMENT for voxel_mm <= 0.
StatusOr<std::vector<Vec3>> VoxelDownsample(std::span<const Vec3> points, double voxel_mm);

// Median distance from a point to its nearest neighbour, over up to `samples` points taken at a
// fixed stride (deterministic). 0 for fewer than two points.
double MedianSpacing(std::span<const Vec3> points, size_t samples = 20000);

// The side of the square of surface each point covers (mm): sqrt(pi r_k^2 / k), r_k the distance
// to the k-th nearest neighbour, median over up to `samples` points at a fixed stride. Unlike the
// nearest-neighbour distance it does not shrink on scan lines (points close along a line, far
// across it). 0 for k or fewer points.
double MedianAreaSpacing(std::span<const Vec3> points, size_t k = 6, size_t samples = 20000);
// The same at a quantile in [0, 1] (0 for a quantile outside it). A high quantile is the spacing
// of one scanner station: where stations overlap the points lie closer, and the median shrinks.
double AreaSpacingQuantile(std::span<const Vec3> points, double quantile, size_t k = 6,
                           size_t samples = 20000);

// INVALID_ARGUMENT for a negative radius or min_neighbors < 1.
StatusOr<RadiusOutlierResult> RemoveRadiusOutliers(std::span<const Vec3> points,
                                                   const RadiusOutlierSettings& settings);

}  // namespace deltavol::preprocess
