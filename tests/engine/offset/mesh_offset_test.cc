#include "offset/mesh_offset.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "mesh/submesh.h"
#include "mesh/topology.h"
#include "support/patches.h"
#include "support/shapes.h"
#include "volume/delta_volume.h"

namespace deltavol {
namespace {

using testing::FlatPatch;
using testing::PointsAtDepth;
using testing::SineBumpPoints;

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
