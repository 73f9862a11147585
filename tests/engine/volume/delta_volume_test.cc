#include "volume/delta_volume.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <array>
#include <cmath>
#include <vector>

#include "mesh/analysis.h"
#include "mesh/submesh.h"
#include "mesh/topology.h"
#include "offset/mesh_offset.h"
#include "support/patches.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

using testing::FlatPatch;
using testing::PointsAtDepth;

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
