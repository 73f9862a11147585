// The scan construction (volume/scan_shell.h) against closed forms: a machined pocket with
// vertical walls (no height field over the CAD face), a chip across a 12-triangle box's edge.
// Points are sampled on the damaged part's exact surface, noise along the surface normal.
#include "volume/scan_shell.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "preprocess/point_normals.h"
#include "spatial/closest_point_index.h"
#include "support/shapes.h"
#include "volume/delta_volume.h"

namespace deltavol::volume {
namespace {

// A rounded rectangle in the xy plane: centre c, half sizes a, b, corner radius r.
struct RoundedRect {
  double cx, cy, a, b, r;
  double Sdf(double x, double y) const {
    const double qx = std::abs(x - cx) - (a - r), qy = std::abs(y - cy) - (b - r);
    return std::hypot(std::max(qx, 0.0), std::max(qy, 0.0)) + std::min(std::max(qx, qy), 0.0) - r;
  }
  double Area() const { return 4 * a * b - (4 - M_PI) * r * r; }
  double Perimeter() const { return 4 * (a - r) + 4 * (b - r) + 2 * M_PI * r; }
  // Point at arc length t along the boundary and its outward normal.
  void At(double t, double* x, double* y, double* nx, double* ny) const {
    const double sx = 2 * (a - r), sy = 2 * (b - r), q = M_PI * r / 2;
    const double seg[8] = {sx, q, sy, q, sx, q, sy, q};
    int k = 0;
    while (k < 7 && t > seg[k]) t -= seg[k++];
    // Start at the bottom edge's left end, counter-clockwise.
    const double corners[4][2] = {{cx + a - r, cy - b + r},
                                  {cx + a - r, cy + b - r},
                                  {cx - a + r, cy + b - r},
                                  {cx - a + r, cy - b + r}};
    const double dirs[4][2] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};
    const double starts[4][2] = {
        {cx - a + r, cy - b}, {cx + a, cy - b + r}, {cx + a - r, cy + b}, {cx - a, cy + b - r}};
    if (k % 2 == 0) {
      const int e = k / 2;
      *x = starts[e][0] + dirs[e][0] * t;
      *y = starts[e][1] + dirs[e][1] * t;
      *nx = dirs[e][1];
      *ny = -dirs[e][0];
    } else {
      const int e = k / 2;
      const double ang = -M_PI / 2 + e * M_PI / 2 + t / r;
      *nx = std::cos(ang);
      *ny = std::sin(ang);
      *x = corners[e][0] + r * *nx;
      *y = corners[e][1] + r * *ny;
    }
  }
};

struct Sampled {
  std::vector<Vec3> points;
  std::vector<Vec3> seeds;  // points deeper than 0.2 mm below the CAD top face
};

// The box [0,40]x[0,30]x[0,20] with a pocket `depth` deep in its top face: points on the top face
// around it, on its walls and its floor, spacing s, noise sigma along the normal.
Sampled SamplePocket(const RoundedRect& rr, double depth, double s, double sigma, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, sigma);
  std::uniform_real_distribution<double> jitter(-0.3 * s, 0.3 * s);
  Sampled out;
  const double top = 20, floor = top - depth;
  auto add = [&](Vec3 p, const Vec3& n) {
    p += noise(rng) * n;
    out.points.push_back(p);
    if (p.z() < top - 0.2) out.seeds.push_back(p);
  };
  for (double x = rr.cx - rr.a - 8; x <= rr.cx + rr.a + 8; x += s) {
    for (double y = rr.cy - rr.b - 8; y <= rr.cy + rr.b + 8; y += s) {
      const double px = x + jitter(rng), py = y + jitter(rng);
      const bool in = rr.Sdf(px, py) < 0;
      add(Vec3(px, py, in ? floor : top), Vec3(0, 0, 1));
    }
  }
  for (double t = 0; t < rr.Perimeter(); t += s) {
    for (double z = floor + 0.5 * s; z < top; z += s) {
      double x, y, nx, ny;
      rr.At(t + jitter(rng), &x, &y, &nx, &ny);
      add(Vec3(x, y, z + jitter(rng)), Vec3(-nx, -ny, 0));  // the wall faces into the pocket
    }
  }
  return out;
}

StatusOr<ScanShellResult> Build(const spatial::ClosestPointIndex& index, const Sampled& s,
                                double spacing, double sigma,
                                const ScanShellSettings& settings = {}) {
  ScanShellInput in;
  for (const Vec3& p : s.seeds) in.box.Extend(p);
  in.seeds = s.seeds;
  in.spacing_mm = spacing;
  in.noise_sigma_mm = sigma;
  in.min_depth_mm = 6 * sigma;
  return BuildScanShells(index, s.points, in, settings);
}

TEST(ScanShell, VerticalWalledPocketMatchesClosedForm) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  const RoundedRect rr{20, 15, 11, 8, 3};
  const double depth = 5, truth = rr.Area() * depth;
  for (double sigma : {0.0, 0.02}) {
    const Sampled s = SamplePocket(rr, depth, 0.15, sigma, 7);
    auto r = Build(**index, s, 0.15, std::max(sigma, 0.005));
    ASSERT_TRUE(r.ok()) << r.status().message();
    ASSERT_EQ(r->shells.size(), 1u);
    const DeltaVolume& dv = r->shells[0].volume;
    EXPECT_TRUE(dv.closed);
    EXPECT_EQ(CountSelfIntersections(dv.shell), 0u);
    EXPECT_NEAR(dv.volume_mm3 / truth - 1, 0, 0.0015)
        << "sigma " << sigma << ": " << dv.volume_mm3 << " vs " << truth;
    EXPECT_NEAR(dv.max_depth_mm, depth, 0.15);
    EXPECT_NEAR(dv.area_mm2 / rr.Area() - 1, 0, 0.05);  // slivers along the rim: +2-3 %
    EXPECT_LT(r->shells[0].unseen_area_mm2, 0.01 * r->shells[0].scan_area_mm2);
  }
}

// A box that holds only part of the damage: the shell is cut by the grid's faces, and says so
// (the pipeline warns); the whole damage's box does not. The grid is first cut to the box that
// can hold the delta around the seeds (volume/grid_box.h): with the seeds of a third of the
// pocket that box cuts the pocket, so the shell is built again on the grid of the whole box, and
// comes out as with every seed (which needed the smaller grid only).
TEST(ScanShell, AShellCutByItsGridSaysSo) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  const RoundedRect rr{20, 15, 11, 8, 3};
  const Sampled s = SamplePocket(rr, 5, 0.2, 0.01, 7);
  auto whole = Build(**index, s, 0.2, 0.01);
  ASSERT_TRUE(whole.ok());
  ASSERT_EQ(whole->shells.size(), 1u);
  EXPECT_FALSE(whole->shells[0].reaches_grid_edge);
  EXPECT_FALSE(whole->grid_rebuilt);
  std::vector<Vec3> third;
  Aabb all, left;
  for (const Vec3& p : s.seeds) {
    all.Extend(p);
    if (p.x() < 14) left.Extend(p), third.push_back(p);
  }
  auto build = [&](const Aabb& box, std::span<const Vec3> seeds) {
    ScanShellInput in;
    in.box = box;
    in.seeds = seeds;
    in.spacing_mm = 0.2;
    in.noise_sigma_mm = 0.01;
    in.min_depth_mm = 0.06;
    return BuildScanShells(**index, s.points, in, {});
  };
  auto cut = build(left, s.seeds);
  ASSERT_TRUE(cut.ok());
  ASSERT_EQ(cut->shells.size(), 1u);
  EXPECT_TRUE(cut->shells[0].reaches_grid_edge);
  EXPECT_LT(cut->shells[0].volume.volume_mm3, 0.8 * whole->shells[0].volume.volume_mm3);

  auto again = build(all, third);
  ASSERT_TRUE(again.ok());
  ASSERT_EQ(again->shells.size(), 1u);
  EXPECT_TRUE(again->grid_rebuilt);
  EXPECT_FALSE(again->shells[0].reaches_grid_edge);
  EXPECT_LT(whole->grid_nodes, again->grid_nodes);
  EXPECT_NEAR(again->shells[0].volume.volume_mm3 / whole->shells[0].volume.volume_mm3 - 1, 0, 1e-9);
}

}  // namespace
}  // namespace deltavol::volume

namespace deltavol::volume {
namespace {

// Points on the box [0,40]x[0,30]x[0,20] with a spherical dent (ball centre c, radius R) in its
// top face: a grid of spacing s over the top face around it, the dent's points on the ball.
Sampled SampleCap(const Vec3& c, double R, double s, double sigma, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, sigma);
  std::uniform_real_distribution<double> jitter(-0.3 * s, 0.3 * s);
  Sampled out;
  const double top = 20;
  for (double x = c.x() - R - 6; x <= c.x() + R + 6; x += s) {
    for (double y = c.y() - R - 6; y <= c.y() + R + 6; y += s) {
      const double px = x + jitter(rng), py = y + jitter(rng);
      const double r2 = (px - c.x()) * (px - c.x()) + (py - c.y()) * (py - c.y());
      const double zb = c.z() - std::sqrt(std::max(0.0, R * R - r2));
      Vec3 p(px, py, top), n(0, 0, 1);
      if (r2 < R * R && zb < top) {
        p.z() = zb;
        n = (c - p).normalized();
      }
      p += noise(rng) * n;
      out.points.push_back(p);
      if (p.z() < top - 0.2) out.seeds.push_back(p);
    }
  }
  return out;
}

// The spherical cap pi h^2 (3R - h) / 3 of a dent in a box face: the dent's rim is a crease at
// 41 degrees where the CAD and the scan surfaces meet; at 0.1-0.2 mm spacing and voxels.
TEST(ScanShell, SphericalCapMatchesClosedForm) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  const double R = 6, depth = 1.5;
  const Vec3 c(20, 15, 20 + R - depth);
  const double truth = M_PI * depth * depth * (3 * R - depth) / 3;
  for (double s : {0.1, 0.2}) {
    for (double sigma : {0.0, 0.02}) {
      const Sampled pts = SampleCap(c, R, s, sigma, 3);
      auto r = Build(**index, pts, s, std::max(sigma, 0.005));
      ASSERT_TRUE(r.ok()) << r.status().message();
      ASSERT_EQ(r->shells.size(), 1u);
      const DeltaVolume& dv = r->shells[0].volume;
      EXPECT_TRUE(dv.closed);
      EXPECT_NEAR(dv.volume_mm3 / truth - 1, 0, 0.003) << "spacing " << s << " sigma " << sigma;
      EXPECT_NEAR(dv.max_depth_mm, depth, 0.05);
    }
  }
}

// The same with 1 thread and with 4: bit-identical shells.
TEST(ScanShell, ThreadCountDoesNotChangeTheShell) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  const Sampled pts = SampleCap(Vec3(20, 15, 24.5), 6, 0.2, 0.02, 5);
  StatusOr<ScanShellResult> one = InternalError("not run"), four = InternalError("not run");
  testing::WithThreads(1, [&] { one = Build(**index, pts, 0.2, 0.02); });
  testing::WithThreads(4, [&] { four = Build(**index, pts, 0.2, 0.02); });
  ASSERT_TRUE(one.ok() && four.ok());
  ASSERT_EQ(one->shells.size(), four->shells.size());
  EXPECT_EQ(one->shells[0].volume.shell.vertices, four->shells[0].volume.shell.vertices);
  EXPECT_EQ(one->shells[0].volume.shell.faces, four->shells[0].volume.shell.faces);
  EXPECT_EQ(one->shells[0].volume.volume_mm3, four->shells[0].volume.volume_mm3);
}

// A wall the scanner did not see: the pocket's +y wall has no points. The volume there is filled
// in, not measured: the shell reports it as unseen area, and the fill is a guess (within 3 %).
TEST(ScanShell, AnUnseenWallIsReported) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  const RoundedRect rr{20, 15, 11, 8, 3};
  Sampled s = SamplePocket(rr, 5, 0.15, 0.02, 9);
  const Sampled all = s;
  std::vector<Vec3> kept;
  for (const Vec3& p : s.points) {
    const bool wall = p.z() < 19.95 && p.z() > 15.05 && p.y() > 22.9 && p.y() < 23.1;
    if (!wall) kept.push_back(p);
  }
  ASSERT_LT(kept.size(), s.points.size());
  s.points = kept;
  auto seen = Build(**index, all, 0.15, 0.02);
  auto r = Build(**index, s, 0.15, 0.02);
  ASSERT_TRUE(r.ok() && seen.ok());
  ASSERT_EQ(r->shells.size(), 1u);
  const double wall = 2 * (rr.a - rr.r) * 5;  // the straight part of the +y wall, mm^2
  EXPECT_LT(seen->shells[0].unseen_area_mm2, 0.01 * wall);
  EXPECT_GT(r->shells[0].unseen_area_mm2, 0.5 * wall);
  EXPECT_TRUE(r->shells[0].volume.closed);
  // Filled, not measured: the unseen wall's nodes take the side of the winding number, or next
  // to the hole that of the seen sheets extended (+1.1 % here, 0.47 mm out at the wall's foot).
  EXPECT_GT(r->conflicted_nodes, 0u);
  EXPECT_NEAR(r->shells[0].volume.volume_mm3 / seen->shells[0].volume.volume_mm3, 1, 0.03);
  // The winding tree and the fill in parallel: the same shell with 1 thread and with 4.
  StatusOr<ScanShellResult> one = InternalError("not run"), four = InternalError("not run");
  testing::WithThreads(1, [&] { one = Build(**index, s, 0.15, 0.02); });
  testing::WithThreads(4, [&] { four = Build(**index, s, 0.15, 0.02); });
  ASSERT_TRUE(one.ok() && four.ok());
  EXPECT_EQ(one->conflicted_nodes, four->conflicted_nodes);
  EXPECT_EQ(one->shells[0].volume.shell.vertices, four->shells[0].volume.shell.vertices);
  EXPECT_EQ(one->shells[0].volume.volume_mm3, four->shells[0].volume.volume_mm3);
}

// Too few points around the region, or none damaged: a clear refusal, not a shell.
TEST(ScanShell, TooFewPointsIsAFailedPrecondition) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  Sampled few;
  for (int k = 0; k < 20; ++k) few.points.push_back(Vec3(20 + 0.1 * k, 15, 19));
  few.seeds = few.points;
  auto r = Build(**index, few, 0.15, 0.02);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(r.status().message().find("at least"), std::string::npos);
  Sampled none = SamplePocket(RoundedRect{20, 15, 11, 8, 3}, 5, 0.3, 0.02, 1);
  none.seeds.clear();
  ScanShellInput in;
  in.box.Extend(Vec3(10, 8, 15));
  in.box.Extend(Vec3(30, 22, 20));
  in.spacing_mm = 0.3;
  EXPECT_EQ(BuildScanShells(**index, none.points, in, {}).status().code(),
            StatusCode::kFailedPrecondition);
  in.spacing_mm = 0;
  in.seeds = none.points;
  EXPECT_EQ(BuildScanShells(**index, none.points, in, {}).status().code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace deltavol::volume

namespace deltavol::volume {
namespace {

// Stray points inside the material (a reflection, a cluster of outliers the outlier removal
// kept): a small sheet 1 mm under the top face beside a pocket. It encloses a void of 0.9 mm^3
// with no opening on the CAD surface, which must not become a second shell; the pocket's shell
// must not change.
TEST(ScanShell, AStrayClusterInsideTheMaterialIsNoShell) {
  auto index = spatial::ClosestPointIndex::Build(testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 20)));
  ASSERT_TRUE(index.ok());
  const RoundedRect rr{20, 15, 6, 4, 1.5};
  const Sampled clean = SamplePocket(rr, 3, 0.15, 0.02, 11);
  Sampled stray = clean;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 40; ++k) {  // a disc of 0.3 mm radius, 0.01 mm thick, at z = 19
    const Vec3 p(30 + 0.3 * u(rng), 15 + 0.3 * u(rng), 19 + 0.01 * u(rng));
    stray.points.push_back(p);
    stray.seeds.push_back(p);
  }
  auto a = Build(**index, clean, 0.15, 0.02);
  auto b = Build(**index, stray, 0.15, 0.02);
  ASSERT_TRUE(a.ok() && b.ok()) << b.status().message();
  ASSERT_EQ(a->shells.size(), 1u);
  ASSERT_EQ(b->shells.size(), 1u);
  EXPECT_NEAR(b->shells[0].volume.volume_mm3, a->shells[0].volume.volume_mm3,
              1e-3 * a->shells[0].volume.volume_mm3);
}

}  // namespace
}  // namespace deltavol::volume
