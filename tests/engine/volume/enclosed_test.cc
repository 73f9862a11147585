// FillEnclosed (volume/enclosed.h): floating material inside a delta volume becomes delta;
// material attached to the part, and the air, do not.
#include "volume/enclosed.h"

#include <gtest/gtest.h>

#include <vector>

namespace deltavol::volume {
namespace {

struct Fields {
  NodeGrid g;
  std::vector<float> a, b, m;
};

// a: inside the CAD below z = 15; b: the delta is a ball of radius 6 around c (material outside
// it), with a material core of radius 1.5 at its centre and optionally a pillar from the core
// down to the material below.
Fields Cavity(bool pillar) {
  Fields f;
  f.g.h = 1;
  f.g.n[0] = f.g.n[1] = f.g.n[2] = 20;
  const Vec3 c(10, 10, 8);
  for (int z = 0; z < 20; ++z) {
    for (int y = 0; y < 20; ++y) {
      for (int x = 0; x < 20; ++x) {
        const Vec3 p(x, y, z);
        const double r = (p - c).norm();
        float b = static_cast<float>(std::max(r - 6, 1.5 - r));
        if (pillar && x == 10 && y == 10 && z < 8) b = 0.5f;
        f.a.push_back(static_cast<float>(z - 15.0));
        f.b.push_back(b);
        f.m.push_back(std::max(f.a.back(), b));
      }
    }
  }
  return f;
}

TEST(FillEnclosed, AFloatingCoreBecomesDeltaAnAttachedOneDoesNot) {
  Fields f = Cavity(false);
  int64_t core = 0;
  for (size_t i = 0; i < f.m.size(); ++i) {
    const Vec3 p = f.g.Node(static_cast<int64_t>(i));
    core += (p - Vec3(10, 10, 8)).norm() <= 1.5;
  }
  const std::vector<float> before = f.m;
  EXPECT_EQ(FillEnclosed(f.g, f.a, f.b, f.m), static_cast<uint64_t>(core));
  for (size_t i = 0; i < f.m.size(); ++i) {
    const bool in_core = (f.g.Node(static_cast<int64_t>(i)) - Vec3(10, 10, 8)).norm() <= 1.5;
    if (in_core) {
      EXPECT_LT(f.m[i], 0);
      EXPECT_LT(f.a[i], 0);
      EXPECT_LT(f.b[i], 0);
    } else {
      EXPECT_EQ(f.m[i], before[i]);
    }
  }
  Fields attached = Cavity(true);
  EXPECT_EQ(FillEnclosed(attached.g, attached.a, attached.b, attached.m), 0u);
}

// An edge from an air node (a >= 0 > b) to a material node (b >= 0 > a) joins them only where
// the maximum of the two interpolants stays >= 0 between them: a dip (a: 0.5 -> -1, b: -1 ->
// 0.5, both -0.25 halfway) is a delta film, so the material is enclosed; complementary fields
// (b = 0.1 - a, a snapped CAD surface: the maximum stays >= 0.05) and a node that is both join.
TEST(FillEnclosed, AirReachesMaterialOnlyWhereTheMaximumStaysOutside) {
  struct Variant {
    const char* name;
    float air_a, air_b, mat_a, mat_b;
    uint64_t filled;
  };
  for (const Variant& v :
       {Variant{"dip", 0.5f, -1, -1, 0.5f, 1}, Variant{"complementary", 1, -0.9f, -1, 1.1f, 0},
        Variant{"shared", 1, 1, -1, 1, 0}}) {
    Fields f;
    f.g.n[0] = f.g.n[1] = f.g.n[2] = 5;
    const int64_t N = f.g.size();
    f.a.assign(N, -1), f.b.assign(N, -1);
    for (int z = 0; z < 5; ++z) {
      for (int y = 0; y < 5; ++y) {
        for (int x = 0; x < 5; ++x) {
          if (x == 0 || y == 0 || z == 0 || x == 4 || y == 4 || z == 4) f.a[f.g.Index(x, y, z)] = 1;
        }
      }
    }
    // Air from the face at (2, 2, 0) to (2, 2, 1), then material at (2, 2, 2).
    f.a[f.g.Index(2, 2, 1)] = v.air_a, f.b[f.g.Index(2, 2, 1)] = v.air_b;
    f.a[f.g.Index(2, 2, 2)] = v.mat_a, f.b[f.g.Index(2, 2, 2)] = v.mat_b;
    for (int64_t i = 0; i < N; ++i) f.m.push_back(std::max(f.a[i], f.b[i]));
    EXPECT_EQ(FillEnclosed(f.g, f.a, f.b, f.m), v.filled) << v.name;
    EXPECT_EQ(f.m[f.g.Index(2, 2, 2)] < 0, v.filled == 1) << v.name;
  }
}

}  // namespace
}  // namespace deltavol::volume
