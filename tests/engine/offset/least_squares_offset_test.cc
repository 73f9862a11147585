#include "offset/least_squares_offset.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "mesh/normals.h"
#include "mesh/submesh.h"
#include "mesh/topology.h"
#include "offset/mesh_offset.h"
#include "spatial/closest_point_index.h"
#include "support/patches.h"
#include "support/shapes.h"
#include "synth/synth.h"
#include "volume/delta_volume.h"

namespace deltavol {
namespace {

using testing::FlatPatch;
using testing::SineBumpPoints;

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
