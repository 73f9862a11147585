#include "mesh/refine.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <vector>

#include "mesh/analysis.h"
#include "mesh/normals.h"
#include "mesh/submesh.h"
#include "mesh/topology.h"
#include "offset/least_squares_offset.h"
#include "offset/mesh_offset.h"
#include "support/shapes.h"
#include "volume/delta_volume.h"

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
