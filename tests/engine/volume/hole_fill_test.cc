// The side of a node behind a hole in the scan (volume/hole_fill.h): the two sheets around the
// hole are extended to their crease, a union at a concave corner (a pocket's floor and wall), an
// intersection at a convex one (a rim).
#include "volume/hole_fill.h"

#include <gtest/gtest.h>

namespace deltavol::volume {
namespace {

struct Oriented {
  std::vector<Vec3> p, n;
  void Add(const Vec3& point, const Vec3& normal) {
    p.push_back(point);
    n.push_back(normal);
  }
};

double Side(const HoleSides& h, double x, double z) {
  double v = 0;
  EXPECT_TRUE(h.Value(Vec3(x, 2, z), &v));
  return v;
}

// A pocket's floor z = 0 (air above, for x < 5) and its wall x = 5 (air at x < 5), both unseen
// within 1.5 mm of their corner, y in [0, 4].
TEST(HoleSides, AConcaveCornerIsTheUnionOfTheSheetsExtended) {
  Oriented o;
  for (double y = 0; y <= 4; y += 0.15) {
    for (double x = 0; x < 3.5; x += 0.15) o.Add(Vec3(x, y, 0), Vec3(0, 0, 1));
    for (double z = 1.5; z < 5; z += 0.15) o.Add(Vec3(5, y, z), Vec3(-1, 0, 0));
  }
  auto h = HoleSides::Build(o.p, o.n, 0.45, 0.9);
  ASSERT_TRUE(h.ok());
  EXPECT_LT(Side(**h, 5.3, 0.6), 0);            // behind the unseen wall: the part
  EXPECT_LT(Side(**h, 5.3, 0.2), 0);            // next to the corner: the part
  EXPECT_GT(Side(**h, 4.6, 0.6), 0);            // in front of it, above the floor: air
  EXPECT_GT(Side(**h, 4.8, 0.15), 0);           // in the corner: air
  EXPECT_LT(Side(**h, 4.6, -0.3), 0);           // under the unseen floor: the part
  EXPECT_NEAR(Side(**h, 4.0, 0.6), 0.6, 0.05);  // the floor's plane, extended
}

// A rim: the top face z = 0 (air above, part at x > 5) and the wall x = 5 (air at x < 5) below
// it, both unseen within 1.5 mm of the edge.
TEST(HoleSides, AConvexEdgeIsTheIntersectionOfTheSheetsExtended) {
  Oriented o;
  for (double y = 0; y <= 4; y += 0.15) {
    for (double x = 6.5; x < 10; x += 0.15) o.Add(Vec3(x, y, 0), Vec3(0, 0, 1));
    for (double z = -5; z < -1.5; z += 0.15) o.Add(Vec3(5, y, z), Vec3(-1, 0, 0));
  }
  auto h = HoleSides::Build(o.p, o.n, 0.45, 0.9);
  ASSERT_TRUE(h.ok());
  EXPECT_LT(Side(**h, 5.3, -0.3), 0);  // inside the edge: the part
  EXPECT_GT(Side(**h, 4.7, -0.3), 0);  // beside the wall: air
  EXPECT_GT(Side(**h, 5.3, 0.3), 0);   // above the face: air
  EXPECT_GT(Side(**h, 4.7, 0.3), 0);   // off the edge: air
}

TEST(HoleSides, BadInputIsRefused) {
  std::vector<Vec3> p = {Vec3(0, 0, 0)}, n;
  EXPECT_EQ(HoleSides::Build(p, n, 0.45, 0.9).status().code(), StatusCode::kInvalidArgument);
  auto empty = HoleSides::Build({}, {}, 0.45, 0.9);
  ASSERT_TRUE(empty.ok());
  double v = 0;
  EXPECT_FALSE((*empty)->Value(Vec3::Zero(), &v));
}

}  // namespace
}  // namespace deltavol::volume
