// The box that can hold a region's delta (volume/grid_box.h) against brute force: a dense sample
// of each triangle inside the box, and a plane with a dent below it.
#include "volume/grid_box.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "support/shapes.h"

namespace deltavol::volume {
namespace {

// The box of a dense barycentric sample of the mesh's triangles, kept where it is inside `box`.
Aabb SampledBounds(const TriangleMesh& m, const Aabb& box, int steps) {
  Aabb out;
  for (const Tri& t : m.faces) {
    for (int i = 0; i <= steps; ++i) {
      for (int j = 0; i + j <= steps; ++j) {
        const double u = double(i) / steps, v = double(j) / steps;
        const Vec3 p = (1 - u - v) * m.vertices[t[0]] + u * m.vertices[t[1]] + v * m.vertices[t[2]];
        if ((p.array() >= box.min.array()).all() && (p.array() <= box.max.array()).all()) {
          out.Extend(p);
        }
      }
    }
  }
  return out;
}

TEST(GridBox, ClippedBoundsMatchADenseSample) {
  // A box's 12 triangles, and random boxes that cut them.
  const TriangleMesh box_mesh = testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20));
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-10, 50);
  int met = 0;
  for (int k = 0; k < 200; ++k) {
    Aabb b;
    b.Extend(Vec3(u(rng), u(rng), u(rng)));
    b.Extend(Vec3(u(rng), u(rng), u(rng)));
    const Aabb exact = ClippedSurfaceBounds(box_mesh, b);
    const Aabb sampled = SampledBounds(box_mesh, b, 400);
    if (sampled.empty()) {
      // The box misses the surface, or meets it in a piece the sample is too coarse to hit.
      // (a piece of a face: one extent 0, the next below the sample's steps).
      Vec3 e = exact.extent();
      std::sort(e.data(), e.data() + 3);
      EXPECT_TRUE(exact.empty() || e[1] < 0.3) << k;
      continue;
    }
    ASSERT_FALSE(exact.empty()) << k;
    ++met;
    // Within the sample's resolution (a step is at most 50 / 400 mm), and never inside it.
    for (int a = 0; a < 3; ++a) {
      EXPECT_LE(exact.min[a], sampled.min[a] + 1e-9) << k;
      EXPECT_GE(exact.max[a], sampled.max[a] - 1e-9) << k;
      EXPECT_NEAR(exact.min[a], sampled.min[a], 0.2) << k;
      EXPECT_NEAR(exact.max[a], sampled.max[a], 0.2) << k;
    }
  }
  EXPECT_GT(met, 50);
  EXPECT_TRUE(ClippedSurfaceBounds(box_mesh, Aabb{}).empty());
}

TEST(GridBox, ADentsBoxIsThinAlongTheFaceNormal) {
  // The top face z = 20 of a box; damaged points 2 mm below it in a 6 x 4 mm patch.
  const TriangleMesh m = testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20));
  std::vector<Vec3> below;
  for (double x = 17; x <= 23; x += 0.5) {
    for (double y = 13; y <= 17; y += 0.5) below.push_back(Vec3(x, y, 18 + 0.1 * std::sin(x)));
  }
  Aabb limit;
  limit.Extend(Vec3(5, 5, 5));
  limit.Extend(Vec3(35, 25, 33));
  const Aabb b = DeltaBounds(m, below, limit, 3, 1);
  ASSERT_FALSE(b.empty());
  // Tangentially the points grown by 3; along z from the deepest point to the face, grown by 1.
  EXPECT_NEAR(b.min.x(), 14, 1e-9);
  EXPECT_NEAR(b.max.x(), 26, 1e-9);
  EXPECT_NEAR(b.min.y(), 10, 1e-9);
  EXPECT_NEAR(b.max.y(), 20, 1e-9);
  double zmin = 1e9;
  for (const Vec3& p : below) zmin = std::min(zmin, p.z());
  EXPECT_NEAR(b.min.z(), zmin - 1, 1e-9);
  EXPECT_NEAR(b.max.z(), 21, 1e-9);
  // Within the limit, and empty without points.
  limit.max.x() = 24;
  EXPECT_NEAR(DeltaBounds(m, below, limit, 3, 1).max.x(), 24, 1e-9);
  EXPECT_TRUE(DeltaBounds(m, {}, limit, 3, 1).empty());
}

}  // namespace
}  // namespace deltavol::volume
