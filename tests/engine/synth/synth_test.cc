#include "synth/synth.h"

#include <gtest/gtest.h>

#include "mesh/analysis.h"
#include "mesh/topology.h"
#include "mesh/weld.h"
#include "spatial/ray_caster.h"
#include "support/shapes.h"
#include "synth/tools.h"

namespace deltavol {
namespace {

// Where a pocket tool can matter on `part`: its box grown by 1 mm (as Generate sets it).
Aabb PocketLimit(const TriangleMesh& part) {
  Aabb limit = ComputeAabb(part.vertices);
  limit.min -= Vec3::Constant(1);
  limit.max += Vec3::Constant(1);
  return limit;
}

synth::SynthSettings Small(synth::Part part) {
  synth::SynthSettings s;
  s.part = part;
  s.size_mm = 30;
  s.spacing_mm = 0.5;
  s.stations = 3;
  return s;
}

TEST(Synth, BoxTruthNumericMatchesClosedForm) {
  // A box face is exact, so the column integration over the mesh must reproduce the cap.
  auto c = synth::Generate(Small(synth::Part::kBox));
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_EQ(c->dents.size(), 1u);
  const auto& d = c->dents[0];
  EXPECT_NEAR(d.volume_mm3, M_PI * 1.5 * 1.5 * (3 * 6 - 1.5) / 3, 1e-9);
  EXPECT_NEAR(d.volume_vs_ref_mm3, d.volume_mm3, 5e-4 * d.volume_mm3);
}

// A deep chip across a box's edge (ball of 8 mm, 5 mm deep, centre 3 mm off the edge along its
// bisector): in the plane across the edge the part is the wedge p >= 3 + |q| (p along the
// bisector, q across it), so the volume is the 2-D integral of the ball's chord 2 sqrt(R^2 - p^2
// - q^2) over the wedge. The column integration cast rays backwards from inside the part and was
// 2.9 % high here.
TEST(Synth, BallVolumeAcrossAnEdgeMatchesTheWedgeIntegral) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(40, 32, 24));
  const double R = 8, a = 3 / std::sqrt(2.0);
  const Vec3 centre(30, -a, 24 + a);
  double wedge = 0;
  const int n = 1500;
  const double hp = 5.0 / n, hq = 10.0 / n;
  for (int i = 0; i < n; ++i) {
    const double p = 3 + (i + 0.5) * hp;
    for (int j = 0; j < n; ++j) {
      const double q = -5 + (j + 0.5) * hq, w2 = R * R - p * p - q * q;
      if (p >= 3 + std::abs(q) && w2 > 0) wedge += 2 * std::sqrt(w2) * hp * hq;
    }
  }
  for (const Vec3& axis : {Vec3(0, -1, 1), Vec3(0.1, -1, 1.2)}) {
    auto v = synth::BallVolumeInMesh(box, centre, R, axis.normalized());
    ASSERT_TRUE(v.ok());
    EXPECT_NEAR(*v, wedge, 2e-4 * wedge);
  }
}

// A ball through two slabs 1 mm apart removes two pieces, each a spherical segment of height
// h = R - 0.5 (pi h^2 (3R - h) / 3); a ball within one slab removes one.
TEST(Synth, ToolSolidCountsTheConnectedPiecesItRemoves) {
  TriangleMesh slabs = testing::Box(Vec3(-10, -10, -3), Vec3(10, 10, -0.5));
  const TriangleMesh upper = testing::Box(Vec3(-10, -10, 0.5), Vec3(10, 10, 3));
  const int base = static_cast<int>(slabs.vertices.size());
  slabs.vertices.insert(slabs.vertices.end(), upper.vertices.begin(), upper.vertices.end());
  for (Tri t : upper.faces) slabs.faces.push_back(Tri(t[0] + base, t[1] + base, t[2] + base));
  auto rc = spatial::RayCaster::Build(slabs);
  ASSERT_TRUE(rc.ok());
  const double R = 2, h = R - 0.5, segment = M_PI * h * h * (3 * R - h) / 3;
  for (const Vec3& axis : {Vec3(0, 0, 1), Vec3(0.3, 0.2, 1), Vec3(1, 0, 0.05)}) {
    const synth::ColumnSolid two =
        synth::ToolSolidInMesh(**rc, synth::BallTool(Vec3(0, 0, 0), R), axis, 400);
    ASSERT_EQ(two.pieces_mm3.size(), 2u) << axis.transpose();
    EXPECT_NEAR(two.pieces_mm3[0], segment, 2e-3 * segment);
    EXPECT_NEAR(two.pieces_mm3[1], segment, 2e-3 * segment);
    EXPECT_NEAR(two.volume_mm3, two.pieces_mm3[0] + two.pieces_mm3[1], 1e-9 * segment);
    const synth::ColumnSolid one =
        synth::ToolSolidInMesh(**rc, synth::BallTool(Vec3(0, 0, 1.75), 1), axis, 400);
    ASSERT_EQ(one.pieces_mm3.size(), 1u) << axis.transpose();
    EXPECT_NEAR(one.pieces_mm3[0], 4 * M_PI / 3, 2e-3 * 4 * M_PI / 3);  // whole, inside one slab
  }
}

// The damaged surface's samples against closed forms: a pocket's floor and walls, a ball's cap
// (2 pi R h) on a face.
TEST(Synth, ToolSolidSamplesTheDamagedSurface) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(40, 32, 24));
  auto rc = spatial::RayCaster::Build(box);
  ASSERT_TRUE(rc.ok());
  const Aabb limit = PocketLimit(box);
  synth::PocketShape s;
  s.o = Vec3(20, 16, 24), s.u = Vec3(1, 0, 0), s.v = Vec3(0, 1, 0), s.w = Vec3(0, 0, 1);
  s.a = 11, s.b = 8, s.r = 3, s.depth = 5;
  const double floor = 4 * s.a * s.b - (4 - M_PI) * s.r * s.r;
  const double walls = (4 * (s.a + s.b) - 8 * s.r + 2 * M_PI * s.r) * s.depth;
  const Vec3 axis = (s.w + 0.31 * s.u + 0.17 * s.v).normalized();
  const synth::ColumnSolid pocket =
      synth::ToolSolidInMesh(**rc, synth::PocketTool(s, limit), axis, 800);
  double area = 0;
  for (const synth::SurfaceSample& x : pocket.surface) area += x.area_mm2;
  EXPECT_NEAR(area, floor + walls, 0.01 * (floor + walls));
  const double R = 6, h = 1.5;
  const synth::ColumnSolid cap = synth::ToolSolidInMesh(
      **rc, synth::BallTool(Vec3(20, 16, 24 + R - h), R), Vec3(0.1, 0.2, 1).normalized(), 500);
  area = 0;
  for (const synth::SurfaceSample& x : cap.surface) {
    EXPECT_NEAR((x.p - Vec3(20, 16, 24 + R - h)).norm(), R, 1e-6);
    area += x.area_mm2;
  }
  EXPECT_NEAR(area, 2 * M_PI * R * h, 0.01 * 2 * M_PI * R * h);
}

// A dent no station sees (one station, looking along +x at a dent on the top face: grazing) is
// unseen all over; seen from ten stations, none of it is.
TEST(Synth, UnseenSurfaceIsWhatNoStationHit) {
  synth::SynthSettings s = Small(synth::Part::kBox);
  s.stations = 1;
  auto blind = synth::Generate(s);
  ASSERT_TRUE(blind.ok()) << blind.status().ToString();
  const synth::Dent& d = blind->dents[0];
  EXPECT_NEAR(d.surface_mm2, 2 * M_PI * d.radius * d.depth, 0.01 * 2 * M_PI * d.radius * d.depth);
  EXPECT_GT(d.unseen_surface_mm2, 0.99 * d.surface_mm2);
  s.stations = 10;
  auto seen = synth::Generate(s);
  ASSERT_TRUE(seen.ok());
  EXPECT_LT(seen->dents[0].unseen_surface_mm2, 0.01 * seen->dents[0].surface_mm2);
  EXPECT_EQ(seen->dents[0].pieces_mm3.size(), 1u);
}

// Runs join across 4-neighbour columns where their t ranges overlap, and not diagonally.
TEST(Synth, ColumnPiecesJoinOverlappingNeighbours) {
  using R = synth::ColumnRun;
  // Row 0: column 0 holds two runs; column 1 one that overlaps the lower. Row 1: column 1 a run
  // over the upper of row 0's column 0 only diagonally (apart), column 2 a run touching nothing.
  const std::vector<std::vector<R>> rows = {{{0, 0, 1}, {0, 2, 3}, {1, 0.5, 1.5}},
                                            {{1, 2.2, 2.8}, {3, 0, 1}}};
  const std::vector<double> p = synth::ColumnPieces(rows, 2.0);
  ASSERT_EQ(p.size(), 4u);
  EXPECT_DOUBLE_EQ(p[0], 4.0);  // (1 + 1) x 2: row 0's lower runs
  EXPECT_DOUBLE_EQ(p[1], 2.0);
  EXPECT_DOUBLE_EQ(p[2], 2.0);
  EXPECT_NEAR(p[3], 1.2, 1e-12);
  // Row 1's column 1 run lifted to overlap row 0's column 1 run: joins it.
  const std::vector<std::vector<R>> joined = {{{0, 0, 1}, {1, 0.5, 1.5}}, {{1, 1.0, 2.0}}};
  ASSERT_EQ(synth::ColumnPieces(joined, 1.0).size(), 1u);
  EXPECT_TRUE(synth::ColumnPieces({}, 1.0).empty());
}

// Pockets: the oblique column integration against closed forms. Vertical walls and a flat floor:
// area x depth; walls drafted by theta: the integral of the growing rounded rectangle's area.
TEST(Synth, PocketTruthMatchesClosedForms) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(40, 32, 24));
  auto rc = spatial::RayCaster::Build(box);
  ASSERT_TRUE(rc.ok());
  const Aabb limit = PocketLimit(box);
  for (double draft : {0.0, 10.0}) {
    synth::PocketShape s;
    s.o = Vec3(20, 16, 24), s.u = Vec3(1, 0, 0), s.v = Vec3(0, 1, 0), s.w = Vec3(0, 0, 1);
    s.a = 11, s.b = 8, s.r = 3, s.depth = 5, s.draft_deg = draft;
    const synth::PocketTool tool(s, limit);
    const double k = std::tan(draft * M_PI / 180), D = s.depth;
    const double exact = 4 * s.a * s.b * D + 2 * (s.a + s.b) * k * D * D +
                         4 * k * k * D * D * D / 3 -
                         (4 - M_PI) * (s.r * s.r * D + s.r * k * D * D + k * k * D * D * D / 3);
    const Vec3 axis = (s.w + 0.31 * s.u + 0.17 * s.v).normalized();
    EXPECT_NEAR(synth::ToolVolumeInMesh(**rc, tool, axis, 800), exact, 2e-5 * exact) << draft;
  }
}

// Every damage kind generates, with its truth, and the scan sees into it.
TEST(Synth, PocketsAndNotchesGenerate) {
  synth::SynthSettings p = Small(synth::Part::kBox);
  p.damage = synth::Damage::kPocket;
  p.dent_depth_mm = 3;
  p.pocket_length_mm = 10, p.pocket_width_mm = 8;
  auto c = synth::Generate(p);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_EQ(c->pockets.size(), 1u);
  EXPECT_NEAR(c->pockets[0].volume_vs_ref_mm3, c->pockets[0].volume_mm3,
              2e-4 * c->pockets[0].volume_mm3);
  synth::SynthSettings n = Small(synth::Part::kTube);
  n.damage = synth::Damage::kNotch;
  n.dent_depth_mm = 4;
  auto t = synth::Generate(n);
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  ASSERT_EQ(t->pockets.size(), 1u);
  // A 6 mm slot 4 mm deep through a 3 mm wall: about 6 x 4 x 3 mm^3.
  EXPECT_NEAR(t->pockets[0].volume_vs_ref_mm3, 72, 4);
  auto w = mesh::WeldMesh(t->ref);
  ASSERT_TRUE(w.ok());
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(w->mesh)));
  n.part = synth::Part::kBox;
  EXPECT_FALSE(synth::Generate(n).ok());  // a notch needs a tube
}

TEST(Synth, CurvedTruthsAgreeWithEachOther) {
  for (synth::Part p : {synth::Part::kSphere, synth::Part::kCylinder}) {
    auto s = Small(p);
    s.chord_mm = 0.001;  // fine tessellation: mesh and analytic part nearly coincide
    auto c = synth::Generate(s);
    ASSERT_TRUE(c.ok());
    const auto& d = c->dents[0];
    EXPECT_NEAR(d.volume_vs_ref_mm3, d.volume_mm3, 2e-3 * d.volume_mm3) << synth::PartName(p);
  }
}

TEST(Synth, MeshesAreClosedAndTheScanIsPosed) {
  for (synth::Part p : {synth::Part::kSphere, synth::Part::kCylinder, synth::Part::kBox}) {
    auto s = Small(p);
    s.max_edge_mm = 2;
    auto c = synth::Generate(s);
    ASSERT_TRUE(c.ok());
    const auto w = mesh::WeldMesh(c->ref);
    ASSERT_TRUE(w.ok());
    EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(w->mesh))) << synth::PartName(p);
    EXPECT_NEAR(mesh::SignedVolume(w->mesh), c->true_volume_mm3, 0.01 * c->true_volume_mm3);
    EXPECT_GT(c->scan.points.size(), 1000u);
    const Eigen::Matrix3d R = c->T_mesh_scan.topLeftCorner(3, 3);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  }
  auto bad = Small(synth::Part::kBox);
  bad.dent_depth_mm = 7;  // deeper than the ball radius
  EXPECT_FALSE(synth::Generate(bad).ok());
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

TEST(Synth, BallVolumeInMeshMatchesClosedForms) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(10, 10, 10));
  const double R = 2, ball = 4.0 / 3.0 * M_PI * R * R * R;
  // Wholly inside, half through a face, a cap of height 1 through a face, wholly outside.
  auto inside = synth::BallVolumeInMesh(box, Vec3(5, 5, 5), R, Vec3(0, 0, 1));
  auto half = synth::BallVolumeInMesh(box, Vec3(5, 5, 10), R, Vec3(0, 0, 1));
  auto cap = synth::BallVolumeInMesh(box, Vec3(5, 5, 11), R, Vec3(0.3, 0.1, 1));
  auto out = synth::BallVolumeInMesh(box, Vec3(5, 5, 20), R, Vec3(0, 0, 1));
  ASSERT_TRUE(inside.ok() && half.ok() && cap.ok() && out.ok());
  EXPECT_NEAR(*inside, ball, 1e-3 * ball);
  EXPECT_NEAR(*half, ball / 2, 1e-3 * ball);
  EXPECT_NEAR(*cap, M_PI * 1 * 1 * (3 * R - 1) / 3, 2e-3 * ball);
  EXPECT_EQ(*out, 0.0);
  EXPECT_FALSE(synth::BallVolumeInMesh(box, Vec3(5, 5, 5), 0, Vec3(0, 0, 1)).ok());
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

// Area of the intersection of two disks of radii a, b whose centres are d apart.
double Lens2d(double a, double b, double d) {
  if (d >= a + b) return 0;
  if (d <= std::abs(a - b)) return M_PI * std::min(a, b) * std::min(a, b);
  const double x = (d * d + a * a - b * b) / (2 * d * a), y = (d * d + b * b - a * a) / (2 * d * b);
  return a * a * std::acos(x) + b * b * std::acos(y) -
         0.5 * std::sqrt((-d + a + b) * (d + a - b) * (d - a + b) * (d + a + b));
}

// The fillet box: closed, the analytic volume, and a ball wholly over the fillet removes what it
// removes from the fillet's cylinder (axis along x through (y, z) = (f, z - f)): slices across
// the axis, each the exact area of two disks' intersection.
TEST(Synth, FilletBoxIsClosedAndItsFilletIsACylinder) {
  auto s = Small(synth::Part::kFillet);
  s.fillet_mm = 5;
  s.chord_mm = 0.0001;  // the chords cut 2/3 x 0.0001 mm under the cap: 2e-4 of its volume
  s.dents = 0;
  auto c = synth::Generate(s);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  const auto w = mesh::WeldMesh(c->ref);
  ASSERT_TRUE(w.ok());
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(w->mesh)));
  EXPECT_NEAR(mesh::SignedVolume(w->mesh), c->true_volume_mm3, 1e-4 * c->true_volume_mm3);
  EXPECT_LT(mesh::SignedVolume(w->mesh), c->true_volume_mm3);  // chords cut inside the arc
  const double f = 5, z = 0.6 * 30, R = 2, depth = 0.6;
  const Vec3 axis_point(0, f, z - f), n = Vec3(0, -1, 1).normalized();
  const Vec3 centre = Vec3(15, 0, 0) + axis_point + (f + R - depth) * n;
  double lens = 0;
  const int slices = 20000;
  for (int i = 0; i < slices; ++i) {
    const double x = -R + (i + 0.5) * 2 * R / slices;
    lens += Lens2d(std::sqrt(R * R - x * x), f, f + R - depth) * 2 * R / slices;
  }
  auto v = synth::BallVolumeInMesh(w->mesh, centre, R, n);
  ASSERT_TRUE(v.ok());
  EXPECT_NEAR(*v, lens, 1e-3 * lens);
  // Refined for --max-edge-mm: still closed, no edge longer.
  s.max_edge_mm = 1.5;
  s.chord_mm = 0.01;
  auto fine = synth::Generate(s);
  ASSERT_TRUE(fine.ok());
  const auto wf = mesh::WeldMesh(fine->ref);
  ASSERT_TRUE(wf.ok());
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(wf->mesh)));
  EXPECT_NEAR(mesh::SignedVolume(wf->mesh), fine->true_volume_mm3, 1e-3 * fine->true_volume_mm3);
  s.fillet_mm = 20;  // above the box's height
  EXPECT_EQ(synth::Generate(s).status().code(), StatusCode::kInvalidArgument);
}

// A caller's mesh: scaled to its largest extent, turned outward, checked closed; small dents on
// its faces are spherical caps.
TEST(Synth, MeshPartIsScaledCheckedAndItsDentsAreCaps) {
  auto s = Small(synth::Part::kMesh);
  s.mesh = testing::Box(Vec3(-5, 1, 2), Vec3(5, 9, 8));  // 10 x 8 x 6
  for (Tri& t : s.mesh.faces) std::swap(t[1], t[2]);     // inside out
  s.dents = 6;
  s.dent_radius_mm = 1;
  s.dent_depth_mm = 0.3;
  auto c = synth::Generate(s);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_NEAR(c->true_volume_mm3, 30 * 24 * 18, 1e-6);
  EXPECT_NEAR(ComputeAabb(c->ref.vertices).max.x(), 30, 1e-9);
  const double cap = M_PI * 0.3 * 0.3 * (3 * 1 - 0.3) / 3, foot = std::sqrt(1 - 0.7 * 0.7);
  int checked = 0;
  for (const auto& d : c->dents) {
    const Vec3 p = d.center - d.normal * (d.radius - d.depth);
    double clear = 1e9;  // distance to the nearest edge of the face the dent is on
    for (int k = 0; k < 3; ++k) {
      if (std::abs(d.normal[k]) > 0.5) continue;
      const double hi = Vec3(30, 24, 18)[k];
      clear = std::min({clear, p[k], hi - p[k]});
    }
    if (clear < foot + 0.05) continue;
    ++checked;
    EXPECT_NEAR(d.volume_vs_ref_mm3, cap, 2e-3 * cap);
  }
  EXPECT_GE(checked, 3);
  TriangleMesh open = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  open.faces.pop_back();
  s.mesh = open;
  const auto bad = synth::Generate(s);
  ASSERT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("not closed"), std::string::npos);
  s.mesh = {};
  EXPECT_EQ(synth::Generate(s).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace deltavol
