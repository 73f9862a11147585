#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "preprocess/mesh_sampling.h"
#include "preprocess/outlier_removal.h"
#include "spatial/closest_point_index.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

std::vector<Vec3> NoisyPlaneWithOutliers(std::mt19937& rng, int n, int outliers) {
  std::uniform_real_distribution<double> u(0, 20), far(-30, 50);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> p;
  for (int i = 0; i < n; ++i) p.emplace_back(u(rng), u(rng), noise(rng));
  for (int i = 0; i < outliers; ++i) p.emplace_back(far(rng), far(rng), far(rng));
  return p;
}

TEST(RadiusOutliers, MatchesBruteForceWithOneAndManyThreads) {
  std::mt19937 rng(3);
  const auto pts = NoisyPlaneWithOutliers(rng, 3000, 60);
  preprocess::RadiusOutlierSettings s;
  s.radius_mm = 0.8;
  s.min_neighbors = 4;
  preprocess::RadiusOutlierResult one, many;
  testing::WithThreads(1, [&] { one = *preprocess::RemoveRadiusOutliers(pts, s); });
  testing::WithThreads(4, [&] { many = *preprocess::RemoveRadiusOutliers(pts, s); });
  EXPECT_EQ(one.keep, many.keep);
  uint64_t removed = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    int neighbours = 0;
    for (size_t j = 0; j < pts.size(); ++j) {
      neighbours += j != i && (pts[i] - pts[j]).squaredNorm() < s.radius_mm * s.radius_mm;
    }
    const uint8_t keep = neighbours >= s.min_neighbors;
    ASSERT_EQ(one.keep[i], keep) << "point " << i << " has " << neighbours << " neighbours";
    removed += !keep;
  }
  EXPECT_EQ(one.removed, removed);
  EXPECT_GE(removed, 55u);  // the far outliers
}

TEST(RadiusOutliers, AutomaticRadiusFromSpacing) {
  std::vector<Vec3> grid;
  for (int i = 0; i < 60; ++i) {
    for (int j = 0; j < 60; ++j) grid.emplace_back(0.25 * i, 0.25 * j, 0);
  }
  EXPECT_NEAR(preprocess::MedianSpacing(grid), 0.25, 1e-12);
  grid.emplace_back(100, 100, 100);
  preprocess::RadiusOutlierSettings s;  // radius 0 = 4 x spacing
  auto r = preprocess::RemoveRadiusOutliers(grid, s);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->radius_mm, 1.0, 1e-12);
  EXPECT_EQ(r->removed, 1u);
  EXPECT_EQ(r->keep.back(), 0);
  s.min_neighbors = 0;
  EXPECT_FALSE(preprocess::RemoveRadiusOutliers(grid, s).ok());
}

TEST(StatisticalOutliers, MatchesBruteForceWithOneAndManyThreads) {
  std::mt19937 rng(4);
  const auto pts = NoisyPlaneWithOutliers(rng, 2000, 40);
  preprocess::StatisticalOutlierSettings s;
  s.enabled = true;
  s.k = 8;
  s.std_ratio = 1.5;
  preprocess::StatisticalOutlierResult one, many;
  testing::WithThreads(1, [&] { one = *preprocess::RemoveStatisticalOutliers(pts, s); });
  testing::WithThreads(4, [&] { many = *preprocess::RemoveStatisticalOutliers(pts, s); });
  EXPECT_EQ(one.keep, many.keep);
  // Brute force: k nearest by sorting all distances.
  std::vector<double> mean_d(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    std::vector<double> d;
    for (size_t j = 0; j < pts.size(); ++j) {
      if (j != i) d.push_back((pts[i] - pts[j]).norm());
    }
    std::partial_sort(d.begin(), d.begin() + s.k, d.end());
    double sum = 0;
    for (int k = 0; k < s.k; ++k) sum += d[k];
    mean_d[i] = sum / s.k;
  }
  double mu = 0, sq = 0;
  for (double d : mean_d) mu += d, sq += d * d;
  mu /= mean_d.size();
  const double sigma = std::sqrt(sq / mean_d.size() - mu * mu);
  EXPECT_NEAR(one.cutoff_mm, mu + s.std_ratio * sigma, 1e-9);
  size_t removed = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (std::abs(mean_d[i] - one.cutoff_mm) < 1e-9) continue;  // rounding at the cut-off
    EXPECT_EQ(one.keep[i], mean_d[i] <= mu + s.std_ratio * sigma) << i;
    removed += mean_d[i] > mu + s.std_ratio * sigma;
  }
  EXPECT_GE(removed, 35u);  // the far outliers are isolated
  s.k = 0;
  EXPECT_FALSE(preprocess::RemoveStatisticalOutliers(pts, s).ok());
}

TEST(VoxelDownsample, CentroidsPerVoxel) {
  const std::vector<Vec3> pts = {Vec3(0.1, 0.1, 0.1), Vec3(0.3, 0.3, 0.3), Vec3(1.5, 0.2, 0.2),
                                 Vec3(1.7, 0.4, 0.4), Vec3(0.2, 0.2, 5.1)};
  auto v = preprocess::VoxelDownsample(pts, 1.0);
  ASSERT_TRUE(v.ok());
  ASSERT_EQ(v->size(), 3u);
  EXPECT_TRUE((*v)[0].isApprox(Vec3(0.2, 0.2, 0.2)));
  EXPECT_TRUE((*v)[1].isApprox(Vec3(0.2, 0.2, 5.1)));
  EXPECT_TRUE((*v)[2].isApprox(Vec3(1.6, 0.3, 0.3)));
  EXPECT_FALSE(preprocess::VoxelDownsample(pts, 0).ok());
}

TEST(MeshSampling, AreaProportionalAndOnTheSurface) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(10, 1, 1));
  const auto pts = preprocess::SampleSurface(box, 4200, 5);
  EXPECT_NEAR(static_cast<double>(pts.size()), 4200, 12);
  auto index = std::move(spatial::ClosestPointIndex::Build(box)).value();
  size_t on_big = 0;
  for (const auto& h : index->QueryBatch(pts)) EXPECT_LT(h.distance(), 1e-9);
  for (const Vec3& p : pts) on_big += p.y() < 1e-9 || p.y() > 1 - 1e-9;
  // Faces y=0 and y=1 hold 20 of the 42 mm^2.
  EXPECT_NEAR(static_cast<double>(on_big) / pts.size(), 20.0 / 42.0, 0.01);
  EXPECT_EQ(preprocess::SampleSurface(box, 100, 7), preprocess::SampleSurface(box, 100, 7));
}

}  // namespace
}  // namespace deltavol
