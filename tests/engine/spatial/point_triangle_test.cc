#include "spatial/point_triangle.h"

#include <gtest/gtest.h>

#include <random>

namespace deltavol {
namespace {

using spatial::ClosestPointOnTriangle;
using spatial::Feature;

// Dense sampling of the triangle by barycentric grid: an upper bound of the true distance that
// converges to it, independent of Ericson's case analysis.
double SampledDistance2(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c, int n) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= n; ++i) {
    for (int j = 0; i + j <= n; ++j) {
      const double u = double(i) / n, v = double(j) / n;
      best = std::min(best, (a + u * (b - a) + v * (c - a) - p).squaredNorm());
    }
  }
  return best;
}

TEST(PointTriangle, MatchesDenseSamplingOnRandomTriangles) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 300; ++trial) {
    const Vec3 a(u(rng), u(rng), u(rng)), b(u(rng), u(rng), u(rng)), c(u(rng), u(rng), u(rng));
    const Vec3 p(2 * u(rng), 2 * u(rng), 2 * u(rng));
    const auto r = ClosestPointOnTriangle(p, a, b, c);
    const double sampled = SampledDistance2(p, a, b, c, 200);
    EXPECT_LE(r.squared_distance, sampled + 1e-12);
    EXPECT_NEAR(std::sqrt(r.squared_distance), std::sqrt(sampled), 2e-2);
    // The barycentric weights reproduce the point and sum to one.
    EXPECT_NEAR(r.bary.sum(), 1.0, 1e-12);
    EXPECT_LE((r.bary[0] * a + r.bary[1] * b + r.bary[2] * c - r.point).norm(), 1e-12);
    EXPECT_GE(r.bary.minCoeff(), -1e-12);
  }
}

TEST(PointTriangle, FeaturesOnVerticesEdgesAndFace) {
  const Vec3 a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  auto r = ClosestPointOnTriangle(Vec3(-1, -1, 1), a, b, c);
  EXPECT_EQ(r.feature, Feature::kVertex);
  EXPECT_EQ(r.local_index, 0);
  r = ClosestPointOnTriangle(Vec3(2, -0.5, 0), a, b, c);
  EXPECT_EQ(r.feature, Feature::kVertex);
  EXPECT_EQ(r.local_index, 1);
  r = ClosestPointOnTriangle(Vec3(0.5, -1, 0), a, b, c);
  EXPECT_EQ(r.feature, Feature::kEdge);
  EXPECT_EQ(r.local_index, 0);
  EXPECT_EQ(r.point, Vec3(0.5, 0, 0));
  r = ClosestPointOnTriangle(Vec3(1, 1, 3), a, b, c);
  EXPECT_EQ(r.feature, Feature::kEdge);
  EXPECT_EQ(r.local_index, 1);
  r = ClosestPointOnTriangle(Vec3(-2, 0.25, 0), a, b, c);
  EXPECT_EQ(r.feature, Feature::kEdge);
  EXPECT_EQ(r.local_index, 2);
  EXPECT_NEAR(r.bary[2], 0.25, 1e-15);
  r = ClosestPointOnTriangle(Vec3(0.2, 0.3, -4), a, b, c);
  EXPECT_EQ(r.feature, Feature::kFace);
  EXPECT_DOUBLE_EQ(r.squared_distance, 16.0);
  // Points exactly on a vertex and an edge.
  r = ClosestPointOnTriangle(b, a, b, c);
  EXPECT_EQ(r.squared_distance, 0.0);
  r = ClosestPointOnTriangle(Vec3(0.5, 0.5, 0), a, b, c);
  EXPECT_EQ(r.squared_distance, 0.0);
}

TEST(PointTriangle, DegenerateTrianglesFallBackToSegments) {
  const Vec3 a(0, 0, 0), b(2, 0, 0), c(1, 0, 0);  // collinear
  auto r = ClosestPointOnTriangle(Vec3(1.5, 1, 0), a, b, c);
  EXPECT_TRUE(std::isfinite(r.squared_distance));
  EXPECT_DOUBLE_EQ(r.squared_distance, 1.0);
  const Vec3 p(3, 3, 3);
  r = ClosestPointOnTriangle(Vec3(4, 3, 3), p, p, p);  // collapsed to a point
  EXPECT_DOUBLE_EQ(r.squared_distance, 1.0);
  EXPECT_EQ(r.feature, Feature::kVertex);
  // A sliver: finite and not worse than its edges.
  const Vec3 s0(0, 0, 0), s1(10, 0, 0), s2(5, 1e-9, 0);
  r = ClosestPointOnTriangle(Vec3(5, 1, 0), s0, s1, s2);
  EXPECT_NEAR(r.squared_distance, 1.0, 1e-8);
}

}  // namespace
}  // namespace deltavol
