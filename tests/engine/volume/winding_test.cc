// The winding number of the scanned part behind a hole (volume/winding.h): the scan inside a box
// closed by the CAD outside it. Ground truth: the inside of the solid the scan samples.
#include "volume/winding.h"

#include <gtest/gtest.h>

#include <random>

#include "support/shapes.h"

namespace deltavol::volume {
namespace {

constexpr double kStep = 0.15;  // scan spacing (mm)

// A 20 mm cube, and the box around its top face's centre in which the scan replaces it.
const TriangleMesh& Cube() {
  static const TriangleMesh m = testing::Box(Vec3(0, 0, 0), Vec3(20, 20, 20));
  return m;
}
const Aabb kBox{Vec3(4, 4, 12), Vec3(16, 16, 22)};

struct Scan {
  std::vector<Vec3> p, n;
  std::vector<double> a;
  void Add(const Vec3& point, const Vec3& normal) {
    p.push_back(point);
    n.push_back(normal);
    a.push_back(kStep * kStep);
  }
  // The top face z = 20 over the box, except the square [lo, hi]^2 (a pocket's opening or a hole).
  void TopFaceWithout(double lo, double hi) {
    for (double x = 4 + kStep / 2; x < 16; x += kStep) {
      for (double y = 4 + kStep / 2; y < 16; y += kStep) {
        if (x > lo && x < hi && y > lo && y < hi) continue;
        Add(Vec3(x, y, 20), Vec3(0, 0, 1));
      }
    }
  }
  // A square pocket [lo, hi]^2, `depth` deep: its floor and four walls, normals into the air.
  void Pocket(double lo, double hi, double depth) {
    for (double x = lo + kStep / 2; x < hi; x += kStep) {
      for (double y = lo + kStep / 2; y < hi; y += kStep)
        Add(Vec3(x, y, 20 - depth), Vec3(0, 0, 1));
    }
    for (double t = lo + kStep / 2; t < hi; t += kStep) {
      for (double z = 20 - depth + kStep / 2; z < 20; z += kStep) {
        Add(Vec3(lo, t, z), Vec3(1, 0, 0));
        Add(Vec3(hi, t, z), Vec3(-1, 0, 0));
        Add(Vec3(t, lo, z), Vec3(0, 1, 0));
        Add(Vec3(t, hi, z), Vec3(0, -1, 0));
      }
    }
  }
};

// The top face with a pocket [6, 14]^2, 4 mm deep.
Scan PocketScan() {
  Scan s;
  s.TopFaceWithout(6, 14);
  s.Pocket(6, 14, 4);
  return s;
}

std::unique_ptr<PartWinding> Build(const Scan& s) {
  auto w = PartWinding::Build(Cube(), kBox, s.p, s.n, s.a);
  EXPECT_TRUE(w.ok()) << w.status().message();
  return w.ok() ? std::move(*w) : nullptr;
}

bool InCube(const Vec3& x) { return (x.array() > 0).all() && (x.array() < 20).all(); }

// The undamaged face: the scan and the CAD agree, so w is the CAD's inside indicator, including
// near the box's faces where the clipped CAD meets the scan's edge.
TEST(PartWinding, AnUndamagedFaceGivesTheCadInside) {
  Scan s;
  s.TopFaceWithout(0, 0);
  auto w = Build(s);
  ASSERT_TRUE(w);
  EXPECT_GT(w->cad_pieces(), 0u);
  for (const Vec3& x : {Vec3(10, 10, 19), Vec3(10, 10, 15), Vec3(10, 10, 21), Vec3(5, 5, 19.5),
                        Vec3(15.5, 10, 18), Vec3(10, 10, 13)}) {
    const double v = w->Value(x, InCube(x));
    EXPECT_NEAR(v, InCube(x) ? 1.0 : 0.0, 0.05) << x.transpose();
  }
}

// A pocket 8 mm wide and 4 mm deep: its air is outside the scanned part (though inside the CAD),
// the material under its floor and beside its walls inside.
TEST(PartWinding, APocketsAirIsOutsideAndItsWallsMaterialInside) {
  const Scan s = PocketScan();
  auto w = Build(s);
  ASSERT_TRUE(w);
  for (const Vec3& x : {Vec3(10, 10, 18), Vec3(7, 7, 16.5), Vec3(13.5, 10, 19.5)}) {
    EXPECT_NEAR(w->Value(x, true), 0.0, 0.1) << x.transpose();
  }
  for (const Vec3& x : {Vec3(10, 10, 15.3), Vec3(5.3, 10, 18), Vec3(14.7, 14.7, 17)}) {
    EXPECT_NEAR(w->Value(x, true), 1.0, 0.1) << x.transpose();
  }
}

// Half of one wall unseen: the winding number still puts the pocket's air outside next to the
// seen walls and the material behind the seen floor inside; at the hole itself it passes 1/2.
TEST(PartWinding, AnUnseenWallKeepsTheSeenSheetsSides) {
  const Scan s = PocketScan();
  Scan holed;
  for (size_t i = 0; i < s.p.size(); ++i) {
    const bool on_wall = std::abs(s.p[i].x() - 14) < 1e-9 && s.p[i].y() < 10;
    if (!on_wall) holed.Add(s.p[i], s.n[i]);
  }
  auto w = Build(holed);
  ASSERT_TRUE(w);
  EXPECT_LT(w->Value(Vec3(10, 10, 18), true), 0.2);    // the pocket's middle: air
  EXPECT_GT(w->Value(Vec3(10, 10, 15.4), true), 0.8);  // under the seen floor: material
  const double at_hole = w->Value(Vec3(14, 7, 18), true);
  EXPECT_GT(at_hole, 0.25);
  EXPECT_LT(at_hole, 0.75);
}

// The tree's far clusters (first order, beta 3) against the direct sum over every element.
TEST(PartWinding, TheTreeAgreesWithTheDirectSum) {
  const Scan s = PocketScan();
  auto w = Build(s);
  ASSERT_TRUE(w);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0, 1);
  double worst = 0;
  for (int k = 0; k < 300; ++k) {
    const Vec3 x(4 + 12 * u(rng), 4 + 12 * u(rng), 12 + 10 * u(rng));
    // Off the sheets by at least a spacing, as the grid's unknown nodes are.
    bool near = false;
    for (const Vec3& p : s.p) near = near || (p - x).squaredNorm() < kStep * kStep;
    if (near) continue;
    worst = std::max(worst, std::abs(w->Value(x, InCube(x)) - w->ValueExact(x, InCube(x))));
  }
  EXPECT_LT(worst, 0.05);  // 0.027 measured with the default beta (3; 0.08 with beta 2)
}

TEST(PartWinding, BadInputIsRefused) {
  Scan s;
  s.Add(Vec3(10, 10, 20), Vec3(0, 0, 1));
  std::vector<double> no_area;
  EXPECT_EQ(PartWinding::Build(Cube(), kBox, s.p, s.n, no_area).status().code(),
            StatusCode::kInvalidArgument);
  std::vector<double> nan_area = {std::nan("")};
  EXPECT_EQ(PartWinding::Build(Cube(), kBox, s.p, s.n, nan_area).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(PartWinding::Build(Cube(), Aabb{}, s.p, s.n, s.a).status().code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace deltavol::volume
