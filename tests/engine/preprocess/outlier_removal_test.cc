#include "preprocess/outlier_removal.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "preprocess/mesh_sampling.h"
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
  s.keep_scan_lines =
      false;  // the paper's rule (the scan-line rule: KeepsAWallSeenAtAGrazingAngle)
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

// Three stations overlapping on a floor (points ~0.05 mm apart) and a wall seen at a grazing
// angle by one of them: its points lie on scan lines 0.15 mm apart along the line and 0.9 mm
// across. The automatic radius keeps the wall and still removes isolated outliers.
TEST(RadiusOutliers, KeepsAWallSeenAtAGrazingAngle) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> jitter(-0.02, 0.02), far(-20, 30);
  std::vector<Vec3> p;
  for (int station = 0; station < 3; ++station) {
    const double shift = 0.05 * station;
    for (double x = 0; x < 10; x += 0.15) {
      for (double y = 0; y < 10; y += 0.15)
        p.emplace_back(x + shift + jitter(rng), y + jitter(rng), 0);
    }
  }
  const size_t wall_begin = p.size();
  for (double y = 0; y < 10; y += 0.9) {
    for (double z = 0.15; z < 5; z += 0.15) p.emplace_back(10, y + jitter(rng), z + jitter(rng));
  }
  const size_t wall_end = p.size();
  for (double x = 10.15; x < 14; x += 0.15) {  // the face above the wall (a pocket's rim)
    for (double y = 0; y < 10; y += 0.15) p.emplace_back(x + jitter(rng), y + jitter(rng), 5);
  }
  const size_t outliers_begin = p.size();
  for (int i = 0; i < 40; ++i) p.emplace_back(far(rng), far(rng), far(rng) + 10);
  StatusOr<preprocess::RadiusOutlierResult> r = InternalError("not run"), r4 = r;
  testing::WithThreads(1, [&] { r = preprocess::RemoveRadiusOutliers(p, {}); });
  testing::WithThreads(4, [&] { r4 = preprocess::RemoveRadiusOutliers(p, {}); });
  ASSERT_TRUE(r.ok() && r4.ok());
  EXPECT_EQ(r->keep, r4->keep);
  // The same radius given explicitly (a grid of cells of the radius, not the shared one): the
  // same points kept.
  preprocess::RadiusOutlierSettings fixed;
  fixed.radius_mm = r->radius_mm;
  EXPECT_EQ(preprocess::RemoveRadiusOutliers(p, fixed)->keep, r->keep);
  EXPECT_LT(r->median_spacing_mm, 0.07);  // the overlap, not one station's 0.15
  size_t wall_kept = 0, outliers_kept = 0;
  for (size_t i = wall_begin; i < wall_end; ++i) wall_kept += r->keep[i];
  for (size_t i = outliers_begin; i < p.size(); ++i) outliers_kept += r->keep[i];
  // All but the ends of each of the 12 lines: the top two at the rim's edge and the bottom one at
  // the floor (their neighbours there lie on the face beside them, not in line).
  EXPECT_GE(wall_kept, wall_end - wall_begin - 36);
  EXPECT_EQ(outliers_kept, 0u);
  // Without the scan-line rule the wall goes: its points have 2 neighbours within 4 x 0.05 mm.
  preprocess::RadiusOutlierSettings plain;
  plain.keep_scan_lines = false;
  auto q = preprocess::RemoveRadiusOutliers(p, plain);
  ASSERT_TRUE(q.ok());
  size_t plain_kept = 0;
  for (size_t i = wall_begin; i < wall_end; ++i) plain_kept += q->keep[i];
  EXPECT_LT(plain_kept, (wall_end - wall_begin) / 10);
}

// The area spacing's quantiles against brute force: sqrt(pi r_k^2 / k), r_k the distance to the
// k-th nearest other point.
TEST(AreaSpacing, QuantilesMatchBruteForce) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Vec3> p;
  for (int i = 0; i < 1500; ++i) p.emplace_back(10 * u(rng), 5 * u(rng) * u(rng), 0);  // graded
  std::vector<double> brute;
  for (size_t i = 0; i < p.size(); ++i) {
    std::vector<double> d;
    for (size_t j = 0; j < p.size(); ++j) {
      if (j != i) d.push_back((p[i] - p[j]).norm());
    }
    std::nth_element(d.begin(), d.begin() + 5, d.end());
    brute.push_back(std::sqrt(M_PI * d[5] * d[5] / 6));
  }
  std::sort(brute.begin(), brute.end());
  for (double q : {0.1, 0.5, 0.9}) {
    EXPECT_DOUBLE_EQ(preprocess::AreaSpacingQuantile(p, q, 6),
                     brute[static_cast<size_t>(q * p.size())])
        << q;
  }
  EXPECT_DOUBLE_EQ(preprocess::MedianAreaSpacing(p, 6), brute[p.size() / 2]);
  EXPECT_EQ(preprocess::AreaSpacingQuantile(p, 1.5, 6), 0.0);
  EXPECT_EQ(preprocess::AreaSpacingQuantile(std::vector<Vec3>(3, Vec3::Zero()), 0.5, 6), 0.0);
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
