#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <random>

#include "mesh/analysis.h"
#include "mesh/normals.h"
#include "mesh/refine.h"
#include "mesh/submesh.h"
#include "mesh/topology.h"
#include "offset/least_squares_offset.h"
#include "offset/mesh_offset.h"
#include "spatial/closest_point_index.h"
#include "support/shapes.h"
#include "synth/synth.h"
#include "volume/delta_volume.h"

namespace deltavol {
namespace {

// (n+1) x (n+1) nodes on z = 0 with spacing h, each quad split along the diagonal that points to
// the centre, so that for n = 2 every triangle contains the centre node.
mesh::Submesh FlatPatch(int n, double h) {
  mesh::Submesh s;
  for (int j = 0; j <= n; ++j) {
    for (int i = 0; i <= n; ++i) s.mesh.vertices.emplace_back(i * h, j * h, 0);
  }
  auto id = [&](int i, int j) { return j * (n + 1) + i; };
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const bool towards = (i < n / 2) == (j < n / 2);
      if (towards) {
        s.mesh.faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
        s.mesh.faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
      } else {
        s.mesh.faces.emplace_back(id(i, j), id(i + 1, j), id(i, j + 1));
        s.mesh.faces.emplace_back(id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
      }
    }
  }
  for (size_t v = 0; v < s.mesh.vertices.size(); ++v) s.parent_vertex.push_back(int32_t(v));
  for (size_t f = 0; f < s.mesh.faces.size(); ++f) s.parent_face.push_back(int32_t(f));
  return s;
}

std::vector<Vec3> PointsAtDepth(double extent, double depth, int n) {
  std::vector<Vec3> p;
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i)
      p.emplace_back((i + 0.5) * extent / n, (j + 0.5) * extent / n, -depth);
  }
  return p;
}

// 20 000 draws over [0, 5]^2 of a dent 0.3 sin(pi x / 5) sin(pi y / 5) deep with 0.02 mm noise;
// with_hole leaves out the points near the centre. Analytic volume 0.3 (10 / pi)^2.
std::vector<Vec3> SineBumpPoints(bool with_hole) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(0, 5);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> pts;
  for (int i = 0; i < 20000; ++i) {
    const double x = u(rng), y = u(rng);
    if (with_hole && std::abs(x - 2.5) < 0.6 && std::abs(y - 2.5) < 0.6) continue;
    pts.emplace_back(x, y, -0.3 * std::sin(M_PI * x / 5) * std::sin(M_PI * y / 5) + noise(rng));
  }
  return pts;
}

TEST(MeshOffset, FirstIterationIsTheMeanProjectedDistance) {
  // 3x3 nodes: one internal node (the centre). Every point lies 1 mm below the flat patch, so
  // every element's distance map holds -1 and Eq. (4) moves the centre by exactly -1.
  const mesh::Submesh patch = FlatPatch(2, 1.0);
  const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
  offset::OffsetSettings s;
  s.max_iterations = 1;
  auto r = offset::OffsetSegment(patch, normals, PointsAtDepth(2.0, 1.0, 40), s);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->iterations, 1);
  EXPECT_NEAR(r->offsets[4], -1.0, 1e-12);
  EXPECT_EQ(r->positions[4], Vec3(1, 1, -1));
  for (int v = 0; v < 9; ++v) {
    if (v == 4) continue;
    EXPECT_EQ(r->boundary[v], 1);
    EXPECT_EQ(r->positions[v], patch.mesh.vertices[v]) << "boundary node " << v << " moved";
  }
}

TEST(MeshOffset, ConvergesOntoAFlatFloorWithBoundaryFixed) {
  const mesh::Submesh patch = FlatPatch(8, 0.5);
  const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
  // Points only over the inner square [1, 3]^2 at depth 0.5 (a flat-bottomed pocket).
  std::vector<Vec3> pts;
  for (const Vec3& p : PointsAtDepth(2.0, 0.5, 60)) pts.push_back(p + Vec3(1, 1, 0));
  offset::OffsetSettings s;
  s.max_iterations = 200;
  s.tolerance_mm = 1e-7;
  auto r = offset::OffsetSegment(patch, normals, pts, s);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->converged);
  for (size_t v = 0; v < patch.mesh.vertices.size(); ++v) {
    const Vec3& p0 = patch.mesh.vertices[v];
    if (r->boundary[v]) {
      EXPECT_EQ(r->positions[v], p0);
    } else if (p0.x() > 1.4 && p0.x() < 2.6 && p0.y() > 1.4 && p0.y() < 2.6) {
      EXPECT_NEAR(r->offsets[v], -0.5, 5e-3) << p0.transpose();  // well inside the pocket
    }
  }
}

TEST(MeshOffset, SameResultWithOneAndManyThreads) {
  const mesh::Submesh patch = FlatPatch(20, 0.25);
  const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
  const std::vector<Vec3> pts = SineBumpPoints(/*with_hole=*/false);
  offset::OffsetResult a, b;
  testing::WithThreads(1, [&] { a = *offset::OffsetSegment(patch, normals, pts, {}); });
  testing::WithThreads(4, [&] { b = *offset::OffsetSegment(patch, normals, pts, {}); });
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.iterations, b.iterations);
  const auto va = volume::BuildDeltaVolume(patch, a, {});
  const auto vb = volume::BuildDeltaVolume(patch, b, {});
  EXPECT_EQ(va.volume_mm3, vb.volume_mm3);
  // Analytic: integral of 0.3 sin(pi x/5) sin(pi y/5) over [0,5]^2 = 0.3 (10/pi)^2.
  EXPECT_NEAR(va.volume_mm3, 0.3 * 100 / (M_PI * M_PI), 0.01 * 0.3 * 100 / (M_PI * M_PI));
}

TEST(DeltaVolume, ShellIsClosedAndItsVolumeIsThePyramid) {
  // Centre node 0.75 mm below a 2 x 2 patch: the shell is a pyramid of volume base * h / 3.
  const mesh::Submesh patch = FlatPatch(2, 1.0);
  offset::OffsetResult off;
  off.positions = patch.mesh.vertices;
  off.offsets.assign(9, 0);
  off.boundary.assign(9, 1);
  off.boundary[4] = 0;
  off.offsets[4] = -0.75;
  off.positions[4] = Vec3(1, 1, -0.75);
  volume::VolumeSettings s;
  s.flatten_boundary = false;
  const auto dv = volume::BuildDeltaVolume(patch, off, s);
  EXPECT_TRUE(dv.closed);
  EXPECT_NEAR(dv.volume_mm3, 4.0 * 0.75 / 3.0, 1e-12);
  EXPECT_NEAR(dv.area_mm2, 4.0, 1e-12);
  EXPECT_NEAR(dv.max_depth_mm, 0.75, 1e-12);
  EXPECT_NEAR(dv.mean_depth_mm, 0.25, 1e-12);
  EXPECT_NEAR(dv.centroid.z(), -0.75 / 4, 1e-12);  // a pyramid's centroid is a quarter up
  EXPECT_EQ(dv.shell.faces.size(), 16u);
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(dv.shell)));
}

// Exact integral of max(0, -o) over a triangle where o is linear with node values o[0..2], by
// brute force: midpoint rule on an n x n barycentric subdivision (area weights).
double NegativePartIntegral(const std::array<double, 3>& o, double area, int n = 200) {
  double sum = 0;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; i + j < n; ++j) {
      // Upward small triangle (i, j) and, unless on the edge, the downward one next to it.
      const double a = (i + 1.0 / 3) / n, b = (j + 1.0 / 3) / n;
      sum += std::max(0.0, -(o[0] * (1 - a - b) + o[1] * a + o[2] * b));
      if (i + j + 1 < n) {
        const double c = (i + 2.0 / 3) / n, d = (j + 2.0 / 3) / n;
        sum += std::max(0.0, -(o[0] * (1 - c - d) + o[1] * c + o[2] * d));
      }
    }
  }
  return sum * area / (static_cast<double>(n) * n);
}

TEST(DeltaVolume, CutAtTheSurfaceKeepsExactlyThePartBelowIt) {
  // Random offsets, many of them above the CAD surface: the shell holds the integral of the
  // negative part of the piecewise-linear offset, no more, and is closed.
  const mesh::Submesh patch = FlatPatch(8, 0.5);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-0.3, 0.2);
  offset::OffsetResult off;
  const mesh::MeshTopology topo = mesh::BuildTopology(patch.mesh);
  off.boundary = topo.boundary_vertex;
  off.positions = patch.mesh.vertices;
  off.offsets.assign(patch.mesh.vertices.size(), 0);
  for (size_t v = 0; v < off.offsets.size(); ++v) {
    if (off.boundary[v]) continue;
    off.offsets[v] = u(rng);
    off.positions[v].z() = off.offsets[v];
  }
  double truth = 0, min_offset = 0;
  for (const Tri& f : patch.mesh.faces) {
    truth += NegativePartIntegral({off.offsets[f[0]], off.offsets[f[1]], off.offsets[f[2]]}, 0.125);
  }
  for (double o : off.offsets) min_offset = std::min(min_offset, o);
  const auto dv = volume::BuildDeltaVolume(patch, off, {});
  EXPECT_TRUE(dv.closed);
  EXPECT_EQ(volume::CountSelfIntersections(dv.shell), 0u);
  EXPECT_NEAR(dv.volume_mm3, truth, 1e-3 * truth);
  EXPECT_LT(dv.area_mm2, 16.0);  // only where the offset is below the surface
  EXPECT_DOUBLE_EQ(dv.max_depth_mm, -min_offset);
  for (const Vec3& v : dv.shell.vertices) EXPECT_LE(v.z(), 0.0);
  // Without the cut, nodes above the surface are put back on it: more volume than the part lost.
  volume::VolumeSettings uncut;
  uncut.clip_at_surface = false;
  uncut.flatten_boundary = false;
  EXPECT_GT(volume::BuildDeltaVolume(patch, off, uncut).volume_mm3, truth * 1.01);
}

TEST(LeastSquaresOffset, SphericalCapDentMatchesItsClosedForm) {
  // A ball of radius R pressed h deep into a flat face: the cap's volume pi h^2 (3R - h) / 3.
  // The rim (radius sqrt(2Rh - h^2) = 3.97 mm) crosses the 0.5 mm elements anywhere; noise-free
  // points on a 0.1 mm grid, the whole face around the dent as the segment.
  const double R = 6, h = 1.5, side = 12;
  const Vec3 centre(6.03, 5.98, R - h);
  const mesh::Submesh patch = FlatPatch(24, 0.5);
  const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
  std::vector<Vec3> pts;
  for (double y = 0.05; y < side; y += 0.1) {
    for (double x = 0.05; x < side; x += 0.1) {
      const double r2 = (x - centre.x()) * (x - centre.x()) + (y - centre.y()) * (y - centre.y());
      const double z = r2 < R * R ? std::min(0.0, centre.z() - std::sqrt(R * R - r2)) : 0.0;
      pts.emplace_back(x, y, z);
    }
  }
  const double truth = M_PI * h * h * (3 * R - h) / 3;
  offset::OffsetResult a, b;
  testing::WithThreads(1, [&] { a = *offset::LeastSquaresOffset(patch, normals, pts, {}); });
  testing::WithThreads(4, [&] { b = *offset::LeastSquaresOffset(patch, normals, pts, {}); });
  EXPECT_EQ(a.offsets, b.offsets);
  EXPECT_TRUE(a.converged);
  const auto dv = volume::BuildDeltaVolume(patch, a, {});
  EXPECT_TRUE(dv.valid());
  EXPECT_EQ(dv.self_intersections, 0u);
  EXPECT_NEAR(dv.volume_mm3, truth, 1e-3 * truth);
  // A cancelled job stops the fit (it checks before every factorization; it never did, and a
  // cancel in this stage took 191 s on a large refined region).
  CancelToken cancel;
  cancel.Cancel();
  EXPECT_EQ(offset::LeastSquaresOffset(patch, normals, pts, {}, {}, &cancel).status().code(),
            StatusCode::kCancelled);
  EXPECT_NEAR(dv.max_depth_mm, h, 0.02);
  // The area of the damaged surface: the rim's disc, pi (2Rh - h^2), plus the elements just
  // outside it where the fit settles a hair (micrometres) below the surface.
  const double disc = M_PI * (2 * R * h - h * h);
  EXPECT_GT(dv.area_mm2, 0.99 * disc);
  EXPECT_LT(dv.area_mm2, 1.1 * disc);
}

TEST(LeastSquaresOffset, ConicalDentsMatchTheirClosedForm) {
  // Cones H = 1.5 mm deep (straight walls, a kink at the rim and at the apex) on 0.5 mm
  // elements, noise-free points on a 0.1 mm grid: volume pi r0^2 H / 3. A wide one (r0 3 mm,
  // slope 0.5) and a narrow pit (r0 1 mm, slope 1.5) that spans two elements: a membrane that
  // let the nodes outside the rim float (acting only below the surface) lost 1.2 % of it.
  for (const auto& [r0, tolerance] : {std::pair{3.0, 5e-4}, std::pair{1.0, 3e-3}}) {
    const double H = 1.5, side = 12;
    const Vec3 apex(6.03, 5.98, -H);
    const mesh::Submesh patch = FlatPatch(24, 0.5);
    const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
    std::vector<Vec3> pts;
    for (double y = 0.05; y < side; y += 0.1) {
      for (double x = 0.05; x < side; x += 0.1) {
        const double r = std::hypot(x - apex.x(), y - apex.y());
        pts.emplace_back(x, y, -std::max(0.0, H * (1 - r / r0)));
      }
    }
    const double truth = M_PI * r0 * r0 * H / 3;
    const auto off = offset::LeastSquaresOffset(patch, normals, pts, {});
    ASSERT_TRUE(off.ok()) << off.status().ToString();
    EXPECT_TRUE(off->converged);
    const auto dv = volume::BuildDeltaVolume(patch, *off, {});
    EXPECT_TRUE(dv.valid());
    EXPECT_NEAR(dv.volume_mm3, truth, tolerance * truth) << "r0 " << r0;
    // No skirt: a node more than one element outside the rim stays on the surface.
    for (size_t v = 0; v < patch.mesh.vertices.size(); ++v) {
      const Vec3& p = patch.mesh.vertices[v];
      if (std::hypot(p.x() - apex.x(), p.y() - apex.y()) > r0 + 0.5) {
        EXPECT_GE(off->offsets[v], -1e-4) << p.transpose();
      }
    }
  }
}

TEST(LeastSquaresOffset, DentInACurvedPartFitsTheMovedSurfaceNotItsLinearisation) {
  // A ball (R 6 mm) pressed 1.5 mm into a 40 mm icosphere (edges ~0.7 mm), noise-free points on
  // the damaged surface, a nearly pure data fit. Offsets along the diverging vertex normals also
  // shift the moved elements sideways; fitted in the first-order model alone, the steep wall
  // came out deeper than the points (+0.21 % here; -0.04 % with the points projected again onto
  // the moved surface). Truth: the ball inside the mesh.
  const double S = 20, R = 6, h = 1.5;
  const TriangleMesh ref = testing::IcoSphere(Vec3::Zero(), S, 5);
  const Vec3 n = Vec3(0.31, 0.17, 1).normalized();
  const Vec3 centre = (S + R - h) * n;
  const auto truth = synth::BallVolumeInMesh(ref, centre, R, n, 400);
  ASSERT_TRUE(truth.ok());
  std::vector<int32_t> faces;
  for (size_t f = 0; f < ref.faces.size(); ++f) {
    const Tri& t = ref.faces[f];
    const Vec3 c = (ref.vertices[t[0]] + ref.vertices[t[1]] + ref.vertices[t[2]]) / 3;
    if ((c - S * n).norm() < 5.5) faces.push_back(static_cast<int32_t>(f));
  }
  const mesh::Submesh patch = mesh::ExtractSubmesh(ref, faces);
  const std::vector<Vec3> all_normals = mesh::VertexNormals(ref, mesh::BuildTopology(ref));
  std::vector<Vec3> normals;
  for (int32_t v : patch.parent_vertex) normals.push_back(all_normals[v]);
  // Points: on the patch's faces outside the ball, and on the ball's surface inside the part.
  std::vector<Vec3> pts;
  for (const Tri& t : patch.mesh.faces) {
    for (int i = 0; i < 8; ++i) {
      for (int j = 0; i + j < 8; ++j) {
        const double a = (i + 0.3) / 8.3, b = (j + 0.3) / 8.3;
        const Vec3 p = (1 - a - b) * patch.mesh.vertices[t[0]] + a * patch.mesh.vertices[t[1]] +
                       b * patch.mesh.vertices[t[2]];
        if ((p - centre).norm() > R) pts.push_back(p);
      }
    }
  }
  auto index = spatial::ClosestPointIndex::Build(ref);
  ASSERT_TRUE(index.ok());
  const int kBall = 60000;  // Fibonacci points on the ball
  for (int k = 0; k < kBall; ++k) {
    const double z = 1 - (k + 0.5) * 2.0 / kBall, a = k * M_PI * (3 - std::sqrt(5.0));
    const Vec3 p = centre + R * Vec3(std::sqrt(1 - z * z) * std::cos(a),
                                     std::sqrt(1 - z * z) * std::sin(a), z);
    if ((*index)->Query(p).signed_distance < 0) pts.push_back(p);
  }
  offset::LeastSquaresSettings ls;
  ls.smoothness = 1e-4;  // the geometry, not the membrane, is under test
  offset::OffsetResult a, b;
  testing::WithThreads(1, [&] { a = *offset::LeastSquaresOffset(patch, normals, pts, ls); });
  testing::WithThreads(4, [&] { b = *offset::LeastSquaresOffset(patch, normals, pts, ls); });
  EXPECT_EQ(a.offsets, b.offsets);
  EXPECT_TRUE(a.converged);
  const auto dv = volume::BuildDeltaVolume(patch, a, {});
  EXPECT_TRUE(dv.valid());
  EXPECT_NEAR(dv.volume_mm3, *truth, 1e-3 * *truth);
}

TEST(DeltaVolume, FlatteningMovesBoundaryNodesWithinTheCadPlane) {
  const mesh::Submesh patch = FlatPatch(6, 0.5);
  const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
  std::vector<Vec3> pts;
  for (const Vec3& p : PointsAtDepth(3.0, 0.2, 80)) {
    const double r = (p - Vec3(1.5, 1.5, 0)).head<2>().norm();
    pts.emplace_back(p.x(), p.y(), -std::max(0.0, 0.4 * (1 - r / 1.2)));
  }
  auto off = offset::OffsetSegment(patch, normals, pts, {});
  ASSERT_TRUE(off.ok());
  volume::VolumeSettings s;
  s.clip_at_surface = false;  // flattening is for the uncut shell
  const auto dv = volume::BuildDeltaVolume(patch, *off, s);
  EXPECT_GT(dv.flattened_nodes, 0u);
  EXPECT_TRUE(dv.closed);
  for (const Vec3& v : dv.shell.vertices) EXPECT_LE(v.z(), 0.01);  // fitted within noise
  for (size_t v = 0; v < patch.mesh.vertices.size(); ++v) {
    if (off->boundary[v]) {
      EXPECT_NEAR(dv.shell.vertices[v].z(), 0, 1e-9);  // stays on z = 0
    }
  }
}

// An L-shaped patch around the edge x-axis of a part occupying y < 0, z < 0: the top face z = 0
// (y = u for u < 0) and the front face y = 0 (z = -u for u > 0), outward normals +z and +y;
// x in [0, 5], u in [-2.5, 2.5] (arc length across the edge), grid step 0.25 mm.
Vec3 LPoint(double x, double u) { return u < 0 ? Vec3(x, u, 0) : Vec3(x, 0, -u); }

mesh::Submesh LPatch() {
  mesh::Submesh s;
  const int nx = 20, nu = 20;
  for (int i = 0; i <= nx; ++i) {
    for (int j = 0; j <= nu; ++j) s.mesh.vertices.push_back(LPoint(0.25 * i, -2.5 + 0.25 * j));
  }
  auto id = [&](int i, int j) { return i * (nu + 1) + j; };
  for (int i = 0; i < nx; ++i) {
    for (int j = 0; j < nu; ++j) {
      // Diagonals towards the centre, as FlatPatch: no interior edge joins two boundary nodes.
      const bool towards = (i < nx / 2) == (j < nu / 2);
      const std::array<Tri, 2> cell =
          towards ? std::array<Tri, 2>{Tri(id(i, j), id(i + 1, j), id(i + 1, j + 1)),
                                       Tri(id(i, j), id(i + 1, j + 1), id(i, j + 1))}
                  : std::array<Tri, 2>{Tri(id(i, j), id(i + 1, j), id(i, j + 1)),
                                       Tri(id(i + 1, j), id(i + 1, j + 1), id(i, j + 1))};
      for (Tri t : cell) {
        const Vec3& a = s.mesh.vertices[t[0]];
        const Vec3 n = (s.mesh.vertices[t[1]] - a).cross(s.mesh.vertices[t[2]] - a);
        const Vec3 out = (j < nu / 2) ? Vec3(0, 0, 1) : Vec3(0, 1, 0);
        if (n.dot(out) < 0) std::swap(t[1], t[2]);
        s.mesh.faces.push_back(t);
      }
    }
  }
  return s;
}

TEST(CommonOffsetDirection, OnlyForSegmentsAcrossSharpEdgesThatSeeOneDirection) {
  EXPECT_FALSE(offset::CommonOffsetDirection(FlatPatch(10, 0.25).mesh, 30).has_value());
  const mesh::Submesh l = LPatch();
  const auto d = offset::CommonOffsetDirection(l.mesh, 30);
  ASSERT_TRUE(d.has_value());
  EXPECT_NEAR((*d - Vec3(0, 1, 1).normalized()).norm(), 0, 1e-9);
  EXPECT_FALSE(offset::CommonOffsetDirection(l.mesh, 0).has_value());  // disabled
  // A gentle 20-degree fold is not a sharp edge at 30 degrees.
  TriangleMesh fold;
  fold.vertices = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0.5, -1, 0),
                   Vec3(0.5, std::cos(20 * M_PI / 180), -std::sin(20 * M_PI / 180))};
  fold.faces = {Tri(0, 2, 1), Tri(0, 1, 3)};
  EXPECT_FALSE(offset::CommonOffsetDirection(fold, 30).has_value());
  EXPECT_TRUE(offset::CommonOffsetDirection(fold, 10).has_value());
  // A fin (two faces back to back, 180 degrees): no direction is seen from both.
  TriangleMesh fin;
  fin.vertices = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 1, -1e-3)};
  fin.faces = {Tri(0, 1, 2), Tri(0, 3, 1)};  // the second folded back under the first
  EXPECT_FALSE(offset::CommonOffsetDirection(fin, 30).has_value());
}

TEST(LeastSquaresOffset, AlongACommonDirectionAcrossASharpEdgeIsExactAndDoesNotFold) {
  // A bump across the edge, offset along d = (0, 1, 1)/sqrt(2):
  //   p = X(x, u) - 0.3 sin(pi x / 5) sin(pi (u + 2.5) / 5) d.
  // Volume between the L surface and the offset surface: integral of |o| (d . n) dA with
  // d . n = 1/sqrt(2) on both faces: 0.3 (10 / pi)^2 / sqrt(2).
  const mesh::Submesh l = LPatch();
  const Vec3 d = Vec3(0, 1, 1).normalized();
  std::vector<Vec3> pts;
  for (double x = 0.05; x < 5; x += 0.1) {
    for (double u = -2.45; u < 2.5; u += 0.1) {
      const double o = -0.3 * std::sin(M_PI * x / 5) * std::sin(M_PI * (u + 2.5) / 5);
      pts.push_back(LPoint(x, u) + o * d);
    }
  }
  const std::vector<Vec3> normals = mesh::VertexNormals(l.mesh, mesh::BuildTopology(l.mesh));
  offset::OffsetResult a, b;
  testing::WithThreads(1, [&] { a = *offset::LeastSquaresOffset(l, normals, pts, {}, d); });
  testing::WithThreads(4, [&] { b = *offset::LeastSquaresOffset(l, normals, pts, {}, d); });
  EXPECT_EQ(a.positions, b.positions);
  // The node on the edge at x = 2.5 moves by the full 0.3 along d.
  const size_t mid = 10 * 21 + 10;
  EXPECT_NEAR(a.offsets[mid], -0.3, 0.01);
  EXPECT_NEAR((a.positions[mid] - (l.mesh.vertices[mid] - 0.3 * d)).norm(), 0, 0.01);
  const auto dv = volume::BuildDeltaVolume(l, a, {});
  const double truth = 0.3 * 100 / (M_PI * M_PI) / std::sqrt(2.0);
  EXPECT_NEAR(dv.volume_mm3, truth, 0.01 * truth);
  EXPECT_TRUE(dv.closed);
  EXPECT_EQ(volume::CountSelfIntersections(dv.shell), 0u);
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

TEST(RefineLongEdges, ConformingAndAreaPreserving) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(10, 6, 4));
  auto r = mesh::RefineLongEdges(box, 1.0);
  ASSERT_TRUE(r.ok());
  EXPECT_LE(mesh::MaxEdgeLength(*r), 1.0);
  EXPECT_GT(r->faces.size(), 100u);
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(*r)));  // conforming, oriented
  EXPECT_NEAR(mesh::SignedVolume(*r), 240.0, 1e-9);
  EXPECT_NEAR(mesh::SurfaceArea(*r), mesh::SurfaceArea(box), 1e-9);
  EXPECT_FALSE(mesh::RefineLongEdges(box, 0).ok());
  EXPECT_EQ(mesh::RefineLongEdges(box, 0.01, 1000).status().code(), StatusCode::kResourceExhausted);
}

// Each face as its three corners (rounded to 1e-7 mm), rotated so the smallest comes first
// (orientation kept), sorted: two meshes with the same faces give the same list.
std::vector<std::array<std::array<int64_t, 3>, 3>> FaceSet(const TriangleMesh& m) {
  std::vector<std::array<std::array<int64_t, 3>, 3>> out;
  for (const Tri& f : m.faces) {
    std::array<std::array<int64_t, 3>, 3> c;
    for (int k = 0; k < 3; ++k) {
      for (int a = 0; a < 3; ++a) c[k][a] = std::llround(m.vertices[f[k]][a] * 1e7);
    }
    std::rotate(c.begin(), std::min_element(c.begin(), c.end()), c.end());
    out.push_back(c);
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Refining inside boxes makes exactly the whole refinement's faces that meet a box, on strips
// (grids), fans and an irregular sphere, with one box and with two far apart.
TEST(RefineLongEdges, InsideBoxesTheFacesOfTheWholeRefinement) {
  const std::vector<std::pair<TriangleMesh, double>> meshes = {
      {testing::Box(Vec3(0, 0, 0), Vec3(40, 30, 8)), 0.7},
      {testing::Cylinder(10, 52, 36, 1), 1.1},
      {testing::IcoSphere(Vec3(1, 2, 3), 12, 1), 0.9}};
  for (const auto& [coarse, edge] : meshes) {
    const Aabb all = ComputeAabb(coarse.vertices);
    const Vec3 size = all.max - all.min;
    Aabb a, b;  // one box near a corner, one in the middle of a face
    a.Extend(all.min - 0.05 * size), a.Extend(all.min + 0.3 * size);
    b.Extend(all.min + Vec3(0.5, 0.6, 0.9).cwiseProduct(size));
    b.Extend(all.min + Vec3(0.7, 0.75, 1.1).cwiseProduct(size));
    auto whole = mesh::RefineLongEdges(coarse, edge);
    ASSERT_TRUE(whole.ok());
    for (const std::vector<Aabb>& keep : {std::vector<Aabb>{a}, std::vector<Aabb>{a, b}}) {
      auto cropped = mesh::RefineLongEdges(coarse, edge, 5'000'000, keep);
      ASSERT_TRUE(cropped.ok());
      TriangleMesh expect = *whole;
      expect.faces.clear();
      for (const Tri& f : whole->faces) {
        Aabb fb;
        for (int k = 0; k < 3; ++k) fb.Extend(whole->vertices[f[k]]);
        bool meets = false;
        for (const Aabb& k : keep) {
          meets = meets || ((fb.min.array() <= k.max.array()).all() &&
                            (k.min.array() <= fb.max.array()).all());
        }
        if (meets) expect.faces.push_back(f);
      }
      ASSERT_GT(expect.faces.size(), 10u);
      EXPECT_LT(expect.faces.size(), whole->faces.size() / 2);
      EXPECT_EQ(FaceSet(*cropped), FaceSet(expect)) << coarse.faces.size() << " faces";
      // Only the vertices its faces use, welded (no two at one place).
      std::vector<int> used(cropped->vertices.size(), 0);
      for (const Tri& f : cropped->faces) used[f[0]] = used[f[1]] = used[f[2]] = 1;
      EXPECT_EQ(std::count(used.begin(), used.end(), 1), static_cast<long>(used.size()));
      const mesh::MeshTopology topo = mesh::BuildTopology(*cropped);
      EXPECT_TRUE(topo.non_manifold_edges.empty() && topo.inconsistent_edges.empty());
    }
  }
  // The crop bounds what is made, not what the whole would need.
  const TriangleMesh plate = testing::Box(Vec3(0, 0, 0), Vec3(400, 400, 8));
  Aabb small;
  small.Extend(Vec3(100, 100, 7)), small.Extend(Vec3(103, 104, 9));
  EXPECT_EQ(mesh::RefineLongEdges(plate, 0.1, 300000).status().code(),
            StatusCode::kResourceExhausted);
  auto few = mesh::RefineLongEdges(plate, 0.1, 300000, std::vector<Aabb>{small});
  ASSERT_TRUE(few.ok()) << few.status().ToString();
  EXPECT_GT(few->faces.size(), 1000u);
  EXPECT_LT(few->faces.size(), 10000u);
}

TEST(RefineLongEdges, CadStripsBecomeGridsWithoutSlivers) {
  // A faceted cylinder as CAD exports it: the side of 52 mm x 1.7 mm strips (two triangles
  // each, sharing their long diagonal), the caps fans. Strips become grids; the caps are split
  // at midpoints; the two meet conformingly.
  const TriangleMesh cyl = testing::Cylinder(10, 52, 36, 1);
  auto r = mesh::RefineLongEdges(cyl, 1.86);
  ASSERT_TRUE(r.ok());
  EXPECT_LE(mesh::MaxEdgeLength(*r), 1.86);
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(*r)));
  EXPECT_NEAR(mesh::SignedVolume(*r), mesh::SignedVolume(cyl), 1e-8);
  EXPECT_NEAR(mesh::SurfaceArea(*r), mesh::SurfaceArea(cyl), 1e-8);
  const std::vector<Vec3> fn = mesh::FaceNormals(*r);
  double side_min_edge = 1e9;
  size_t side_faces = 0;
  for (size_t f = 0; f < r->faces.size(); ++f) {
    if (std::abs(fn[f].z()) > 0.5) continue;  // a cap face
    ++side_faces;
    for (int k = 0; k < 3; ++k) {
      side_min_edge =
          std::min(side_min_edge,
                   (r->vertices[r->faces[f][k]] - r->vertices[r->faces[f][(k + 1) % 3]]).norm());
    }
  }
  // 36 strips of 32 x 2 cells (halvings of 52 mm and of 1.74 mm), two triangles per cell.
  EXPECT_EQ(side_faces, 36u * 32 * 2 * 2);
  EXPECT_GT(side_min_edge, 0.8);  // split at midpoints instead: edges down to ~0.03 mm
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

TEST(LeastSquaresOffset, FitsABumpFillsNodesWithoutPointsAndIsDeterministic) {
  const mesh::Submesh patch = FlatPatch(20, 0.25);
  const std::vector<Vec3> normals(patch.mesh.vertices.size(), Vec3(0, 0, 1));
  const std::vector<Vec3> pts = SineBumpPoints(/*with_hole=*/true);
  offset::OffsetResult a, b;
  testing::WithThreads(1, [&] { a = *offset::LeastSquaresOffset(patch, normals, pts, {}); });
  testing::WithThreads(4, [&] { b = *offset::LeastSquaresOffset(patch, normals, pts, {}); });
  EXPECT_EQ(a.positions, b.positions);
  for (size_t v = 0; v < patch.mesh.vertices.size(); ++v) {
    if (a.boundary[v]) {
      EXPECT_EQ(a.offsets[v], 0.0);
    }
  }
  // The centre node got no point; the membrane carries it near the true -0.3.
  const size_t centre = 10 * 21 + 10;
  EXPECT_NEAR(a.offsets[centre], -0.3, 0.03);
  const auto dv = volume::BuildDeltaVolume(patch, a, {});
  const double truth = 0.3 * 100 / (M_PI * M_PI);
  EXPECT_NEAR(dv.volume_mm3, truth, 0.01 * truth);
  EXPECT_TRUE(dv.closed);
  offset::LeastSquaresSettings bad;
  bad.smoothness = 0;
  EXPECT_FALSE(offset::LeastSquaresOffset(patch, normals, pts, bad).ok());
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

TEST(DeltaVolume, SelfIntersectionCheck) {
  EXPECT_EQ(volume::CountSelfIntersections(testing::IcoSphere(Vec3(0, 0, 0), 5, 2)), 0u);
  // Two overlapping closed boxes in one mesh: edges of each cross faces of the other.
  const TriangleMesh two = testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(2, 2, 2)),
                                          testing::Box(Vec3(1, 1, 1), Vec3(3, 3.1, 3.2)));
  EXPECT_GT(volume::CountSelfIntersections(two), 0u);
  const TriangleMesh apart = testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)),
                                            testing::Box(Vec3(2, 2, 2), Vec3(3, 3, 3)));
  EXPECT_EQ(volume::CountSelfIntersections(apart), 0u);
}

// Brute force: segment-triangle crossings (Moller-Trumbore) of every edge with every face that
// shares no vertex with it.
uint64_t BruteCrossings(const TriangleMesh& m) {
  const mesh::MeshTopology topo = mesh::BuildTopology(m);
  uint64_t n = 0;
  for (const auto& e : topo.edges) {
    const Vec3 &a = m.vertices[e[0]], &b = m.vertices[e[1]];
    for (const Tri& f : m.faces) {
      if ((f.array() == e[0]).any() || (f.array() == e[1]).any()) continue;
      const Vec3 &p0 = m.vertices[f[0]], e1 = m.vertices[f[1]] - p0, e2 = m.vertices[f[2]] - p0;
      const Vec3 d = b - a, q = d.cross(e2);
      const double det = e1.dot(q);
      if (std::abs(det) < 1e-14) continue;
      const Vec3 s = a - p0;
      const double u = s.dot(q) / det, v = d.dot(s.cross(e1)) / det, t = e2.dot(s.cross(e1)) / det;
      if (u > 0 && v > 0 && u + v < 1 && t > 0 && t < 1) ++n;
    }
  }
  return n;
}

TEST(DeltaVolume, SelfIntersectionCountMatchesBruteForceOnAnyThreadCount) {
  // Two overlapping icospheres (1280 faces each) in one mesh, in general position.
  const TriangleMesh two = testing::Merge(testing::IcoSphere(Vec3(0, 0, 0), 5, 3),
                                          testing::IcoSphere(Vec3(3.1, 1.3, 0.7), 4, 3));
  const uint64_t brute = BruteCrossings(two);
  ASSERT_GT(brute, 100u);
  for (int threads : {1, 4}) {
    tbb::task_arena arena(threads);
    uint64_t count = 0;
    arena.execute([&] { count = volume::CountSelfIntersections(two); });
    EXPECT_EQ(count, brute) << threads << " thread(s)";
  }
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

// A disc of radius `radius` on z = 0 as a polar fan: `rings` rings of `per_ring` nodes around a
// centre node, so the inner elements are slivers meeting at a node of valence `per_ring`
// (like the pole of a UV sphere or a CAD fan around a hole).
mesh::Submesh PolarFan(double radius, int rings, int per_ring) {
  mesh::Submesh s;
  s.mesh.vertices.emplace_back(0, 0, 0);
  for (int r = 1; r <= rings; ++r) {
    for (int k = 0; k < per_ring; ++k) {
      const double a = 2 * M_PI * k / per_ring, rr = radius * r / rings;
      s.mesh.vertices.emplace_back(rr * std::cos(a), rr * std::sin(a), 0);
    }
  }
  auto id = [&](int r, int k) { return 1 + (r - 1) * per_ring + (k % per_ring); };
  for (int k = 0; k < per_ring; ++k) s.mesh.faces.emplace_back(0, id(1, k), id(1, k + 1));
  for (int r = 1; r < rings; ++r) {
    for (int k = 0; k < per_ring; ++k) {
      s.mesh.faces.emplace_back(id(r, k), id(r + 1, k), id(r + 1, k + 1));
      s.mesh.faces.emplace_back(id(r, k), id(r + 1, k + 1), id(r, k + 1));
    }
  }
  for (size_t v = 0; v < s.mesh.vertices.size(); ++v) s.parent_vertex.push_back(int32_t(v));
  return s;
}

TEST(LeastSquaresOffset, DentVolumeDoesNotDependOnTheTessellation) {
  // A spherical cap (R 6, h 1.5, rim 3.97 mm) centred on a fan's centre node, where 720 slivers
  // meet; noise-free points on a 0.2 mm grid, sparser than the inner elements.
  const double R = 6, h = 1.5, truth = M_PI * h * h * (3 * R - h) / 3;
  std::vector<Vec3> pts;
  for (double y = -5.9; y < 6; y += 0.2) {
    for (double x = -5.9; x < 6; x += 0.2) {
      if (x * x + y * y > 5.9 * 5.9) continue;
      const double r2 = x * x + y * y;
      pts.emplace_back(x, y, r2 < R * R ? std::min(0.0, (R - h) - std::sqrt(R * R - r2)) : 0.0);
    }
  }
  for (const auto& [rings, per_ring] : {std::pair{24, 720}, std::pair{48, 96}}) {
    const mesh::Submesh fan = PolarFan(6, rings, per_ring);
    const std::vector<Vec3> normals(fan.mesh.vertices.size(), Vec3(0, 0, 1));
    auto off = offset::LeastSquaresOffset(fan, normals, pts, {});
    ASSERT_TRUE(off.ok());
    const auto dv = volume::BuildDeltaVolume(fan, *off, {});
    EXPECT_TRUE(dv.valid());
    EXPECT_NEAR(dv.volume_mm3, truth, 0.005 * truth) << rings << " rings of " << per_ring;
  }
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

// A 1 x n strip of unit squares on z = 0, each split by a diagonal: every node is a boundary
// node, so every interior edge (the n - 1 rungs and the n diagonals) joins two of them.
mesh::Submesh Strip(int n) {
  mesh::Submesh s;
  for (int i = 0; i <= n; ++i) {
    s.mesh.vertices.emplace_back(i, 0, 0);
    s.mesh.vertices.emplace_back(i, 1, 0);
  }
  for (int i = 0; i < n; ++i) {
    const int a = 2 * i, b = 2 * i + 2, c = 2 * i + 3, d = 2 * i + 1;
    s.mesh.faces.emplace_back(a, b, c);
    s.mesh.faces.emplace_back(a, c, d);
  }
  for (size_t v = 0; v < s.mesh.vertices.size(); ++v) s.parent_vertex.push_back(int32_t(v));
  for (size_t f = 0; f < s.mesh.faces.size(); ++f) s.parent_face.push_back(int32_t(100 + f));
  return s;
}

TEST(SplitPinchEdges, EveryInteriorEdgeBetweenBoundaryNodesGetsAnInternalMidpoint) {
  const mesh::Submesh strip = Strip(4);
  size_t splits = 0;
  const mesh::Submesh out = mesh::SplitPinchEdges(strip, &splits);
  EXPECT_EQ(splits, 7u);  // 3 rungs + 4 diagonals
  ASSERT_EQ(out.mesh.vertices.size(), strip.mesh.vertices.size() + 7);
  for (size_t v = 0; v < strip.mesh.vertices.size(); ++v) {
    EXPECT_EQ(out.mesh.vertices[v], strip.mesh.vertices[v]);  // ids kept
    EXPECT_EQ(out.parent_vertex[v], strip.parent_vertex[v]);
  }
  for (size_t v = strip.mesh.vertices.size(); v < out.mesh.vertices.size(); ++v) {
    EXPECT_EQ(out.parent_vertex[v], -1);
  }
  ASSERT_EQ(out.parent_face.size(), out.mesh.faces.size());
  for (int32_t p : out.parent_face) EXPECT_TRUE(p >= 100 && p < 108);
  EXPECT_NEAR(mesh::SurfaceArea(out.mesh), 4.0, 1e-12);
  const mesh::MeshTopology topo = mesh::BuildTopology(out.mesh);
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    const bool interior = topo.edge_faces.row(static_cast<int32_t>(e)).size() == 2;
    EXPECT_FALSE(interior && topo.boundary_vertex[topo.edges[e][0]] &&
                 topo.boundary_vertex[topo.edges[e][1]]);
  }
  for (size_t f = 0; f < out.mesh.faces.size(); ++f) {  // orientation kept: all up
    const Tri& t = out.mesh.faces[f];
    const Vec3 n = (out.mesh.vertices[t[1]] - out.mesh.vertices[t[0]])
                       .cross(out.mesh.vertices[t[2]] - out.mesh.vertices[t[0]]);
    EXPECT_GT(n.z(), 0);
  }
  size_t none = 1;
  mesh::SplitPinchEdges(out, &none);
  EXPECT_EQ(none, 0u);
}

TEST(SplitPinchEdges, GiveAStripOfBoundaryNodesAClosedShell) {
  // Points 0.2 mm under a strip: without the split no node can move (no volume); with it the
  // midpoints carry the dent and the shell is valid.
  const mesh::Submesh strip = Strip(4);
  std::vector<Vec3> pts;
  for (double x = 0.025; x < 4; x += 0.05) {
    for (double y = 0.025; y < 1; y += 0.05) pts.emplace_back(x, y, -0.2);
  }
  const std::vector<Vec3> up(strip.mesh.vertices.size(), Vec3(0, 0, 1));
  auto plain = offset::LeastSquaresOffset(strip, up, pts, {});
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(volume::BuildDeltaVolume(strip, *plain, {}).volume_mm3, 0.0);
  const mesh::Submesh split = mesh::SplitPinchEdges(strip);
  const std::vector<Vec3> up2(split.mesh.vertices.size(), Vec3(0, 0, 1));
  auto fitted = offset::LeastSquaresOffset(split, up2, pts, {});
  ASSERT_TRUE(fitted.ok());
  const auto dv = volume::BuildDeltaVolume(split, *fitted, {});
  EXPECT_TRUE(dv.valid());
  EXPECT_GT(dv.volume_mm3, 0.1);
  EXPECT_LT(dv.volume_mm3, 0.8);  // below the 4 mm^2 x 0.2 mm slab: the boundary stays at 0
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

TEST(DropShallowPatches, OnlyPatchesShallowerThanTheFloorGoBackOnTheSurface) {
  // 9 x 9 nodes, spacing 1: a deep patch around (2, 2), a shallow one around (6, 6), separated
  // by nodes at 0; one node above the surface.
  mesh::Submesh patch;
  for (int j = 0; j <= 8; ++j) {
    for (int i = 0; i <= 8; ++i) patch.mesh.vertices.emplace_back(i, j, 0);
  }
  for (int j = 0; j < 8; ++j) {
    for (int i = 0; i < 8; ++i) {
      const int a = j * 9 + i;
      patch.mesh.faces.emplace_back(a, a + 1, a + 10);
      patch.mesh.faces.emplace_back(a, a + 10, a + 9);
    }
  }
  offset::OffsetResult off;
  off.offsets.assign(81, 0.0);
  off.boundary.assign(81, 0);
  off.positions = patch.mesh.vertices;
  auto set = [&](int i, int j, double o) {
    off.offsets[j * 9 + i] = o;
    off.positions[j * 9 + i].z() = o;
  };
  set(2, 2, -0.5);
  set(2, 3, -0.04);
  set(3, 2, -0.02);
  set(6, 6, -0.01);
  set(6, 7, -0.03);
  set(4, 6, 0.02);
  const size_t dropped = offset::DropShallowPatches(patch.mesh, 0.05, &off);
  EXPECT_EQ(dropped, 2u);  // (6, 6) and (6, 7)
  EXPECT_EQ(off.offsets[6 * 9 + 6], 0.0);
  EXPECT_EQ(off.offsets[7 * 9 + 6], 0.0);
  EXPECT_EQ(off.positions[7 * 9 + 6], patch.mesh.vertices[7 * 9 + 6]);
  EXPECT_EQ(off.offsets[2 * 9 + 2], -0.5);  // the deep patch is kept whole, its rim too
  EXPECT_EQ(off.offsets[3 * 9 + 2], -0.04);
  EXPECT_EQ(off.offsets[2 * 9 + 3], -0.02);
  EXPECT_EQ(off.offsets[6 * 9 + 4], 0.02);                         // above the surface: not a patch
  EXPECT_EQ(offset::DropShallowPatches(patch.mesh, 0, &off), 0u);  // disabled
}

TEST(DropInsignificantNodes, NoiseLevelNodesGoBackButNeverPinchTheShell) {
  // 9 x 9 nodes (spacing 0.5, boundary ring fixed), internal nodes 0.5 mm deep except column
  // i = 1 (next to the boundary) and two neighbours inside, (3, 4) and (4, 4), 1 um deep. Noise
  // 0.02 mm, each node holding 4 points: 2 sigma of an offset = 0.02 mm.
  const mesh::Submesh patch = FlatPatch(8, 0.5);
  offset::OffsetResult off;
  const mesh::MeshTopology topo = mesh::BuildTopology(patch.mesh);
  off.boundary = topo.boundary_vertex;
  off.positions = patch.mesh.vertices;
  off.offsets.assign(81, 0.0);
  off.node_weight.assign(81, 4.0);
  auto set = [&](int i, int j, double o) {
    off.offsets[j * 9 + i] = o;
    off.positions[j * 9 + i].z() = o;
  };
  for (int j = 1; j < 8; ++j) {
    for (int i = 1; i < 8; ++i) set(i, j, i == 1 ? -0.001 : -0.5);
  }
  set(3, 4, -0.001);
  set(4, 4, -0.001);
  // Both inner nodes on the surface would leave their edge to four faces of the shell.
  offset::OffsetResult pinched = off;
  pinched.offsets[4 * 9 + 3] = pinched.offsets[4 * 9 + 4] = 0;
  EXPECT_FALSE(volume::BuildDeltaVolume(patch, pinched, {}).closed);

  const double before = volume::BuildDeltaVolume(patch, off, {}).volume_mm3;
  EXPECT_EQ(offset::DropInsignificantNodes(patch.mesh, 0.02, 2, &off), 7u);  // column 1
  for (int j = 1; j < 8; ++j) {
    EXPECT_EQ(off.offsets[j * 9 + 1], 0.0);
    EXPECT_EQ(off.positions[j * 9 + 1], patch.mesh.vertices[j * 9 + 1]);
  }
  EXPECT_EQ(off.offsets[4 * 9 + 3], -0.001);
  EXPECT_EQ(off.offsets[4 * 9 + 4], -0.001);
  const auto dv = volume::BuildDeltaVolume(patch, off, {});
  EXPECT_TRUE(dv.valid());
  EXPECT_LT(dv.volume_mm3, before);
  // More points per node: less noise, nothing is insignificant; no weights (Algorithm 1) or
  // sigmas = 0: disabled.
  offset::OffsetResult dense = pinched;
  dense.offsets[4 * 9 + 3] = dense.offsets[4 * 9 + 4] = -0.001;
  dense.node_weight.assign(81, 1e4);
  EXPECT_EQ(offset::DropInsignificantNodes(patch.mesh, 0.02, 2, &dense), 0u);
  dense.node_weight.clear();
  EXPECT_EQ(offset::DropInsignificantNodes(patch.mesh, 0.02, 2, &dense), 0u);
  EXPECT_EQ(offset::DropInsignificantNodes(patch.mesh, 0.02, 0, &off), 0u);
}

}  // namespace
}  // namespace deltavol
