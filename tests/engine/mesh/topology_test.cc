#include "mesh/topology.h"

#include <gtest/gtest.h>

#include <cmath>

#include "mesh/analysis.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

TEST(Topology, ClosedBox) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(2, 3, 4));
  const mesh::MeshTopology t = mesh::BuildTopology(box);
  EXPECT_EQ(t.edges.size(), 18u);
  EXPECT_TRUE(t.boundary_edges.empty());
  EXPECT_TRUE(t.non_manifold_edges.empty());
  EXPECT_TRUE(t.inconsistent_edges.empty());
  EXPECT_TRUE(mesh::IsWatertight(t));
  ASSERT_EQ(t.vertex_faces.rows(), 8u);
  size_t incidences = 0;
  for (size_t v = 0; v < 8; ++v) {
    for (int32_t f : t.vertex_faces.row(v)) {
      const Tri& tri = box.faces[f];
      EXPECT_TRUE(tri[0] == int(v) || tri[1] == int(v) || tri[2] == int(v));
    }
    incidences += t.vertex_faces.row(v).size();
  }
  EXPECT_EQ(incidences, 36u);
  for (size_t f = 0; f < 12; ++f) {
    EXPECT_EQ(t.face_faces.row(f).size(), 3u);
    for (int k = 0; k < 3; ++k) {
      const auto& e = t.edges[t.face_edges[f][k]];
      const int a = box.faces[f][k], b = box.faces[f][(k + 1) % 3];
      EXPECT_EQ(e[0], std::min(a, b));
      EXPECT_EQ(e[1], std::max(a, b));
    }
  }
  EXPECT_DOUBLE_EQ(mesh::SignedVolume(box), 24.0);
  EXPECT_DOUBLE_EQ(mesh::SurfaceArea(box), 2 * (6 + 8 + 12));
}

TEST(Topology, OpenBoxHasBoundary) {
  TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  box.faces.erase(box.faces.begin() + 2, box.faces.begin() + 4);  // remove the top quad
  const mesh::MeshTopology t = mesh::BuildTopology(box);
  EXPECT_EQ(t.boundary_edges.size(), 4u);
  int boundary_vertices = 0;
  for (uint8_t b : t.boundary_vertex) boundary_vertices += b;
  EXPECT_EQ(boundary_vertices, 4);
  EXPECT_FALSE(mesh::IsWatertight(t));
  for (int32_t e : t.boundary_edges) EXPECT_TRUE(t.is_boundary_edge(e));
}

TEST(Topology, NonManifoldAndInconsistentEdges) {
  TriangleMesh fin;
  fin.vertices = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, -1, 0), Vec3(0, 0, 1)};
  fin.faces = {Tri(0, 1, 2), Tri(1, 0, 3), Tri(0, 1, 4)};  // three faces on edge (0,1)
  const mesh::MeshTopology t = mesh::BuildTopology(fin);
  ASSERT_EQ(t.non_manifold_edges.size(), 1u);
  EXPECT_EQ(t.edges[t.non_manifold_edges[0]], (std::array<int32_t, 2>{0, 1}));
  EXPECT_EQ(t.face_faces.row(0).size(), 2u);

  TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  std::swap(box.faces[0][1], box.faces[0][2]);  // flip one triangle
  const mesh::MeshTopology b = mesh::BuildTopology(box);
  EXPECT_EQ(b.inconsistent_edges.size(), 3u);
  EXPECT_FALSE(mesh::IsWatertight(b));
}

TEST(Topology, ComponentsAndVolumeOfTwoParts) {
  const TriangleMesh two = testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)),
                                          testing::Box(Vec3(5, 5, 5), Vec3(7, 7, 7)));
  const mesh::MeshTopology t = mesh::BuildTopology(two);
  const mesh::Components c = mesh::FaceComponents(two, t);
  EXPECT_EQ(c.count, 2);
  EXPECT_EQ(c.face_label[0], 0);
  EXPECT_EQ(c.face_label[12], 1);
  EXPECT_DOUBLE_EQ(mesh::SignedVolume(two), 1.0 + 8.0);
}

TEST(Topology, VolumeOfSphereAndCylinderConverges) {
  const double r = 12.5;
  const double exact = 4.0 / 3.0 * M_PI * r * r * r;
  // Inscribed polyhedra: below the sphere, with an error that shrinks ~4x per subdivision.
  const double e4 = exact - mesh::SignedVolume(testing::IcoSphere(Vec3(100, 200, 300), r, 4));
  const double e5 = exact - mesh::SignedVolume(testing::IcoSphere(Vec3(100, 200, 300), r, 5));
  EXPECT_GT(e5, 0);
  EXPECT_LT(e5, 1e-3 * exact);
  EXPECT_NEAR(e4 / e5, 4.0, 0.2);
  // A prism with n sides inscribed in a circle: exact area (n/2) r^2 sin(2 pi / n) times height.
  const int n = 64;
  const TriangleMesh cyl = testing::Cylinder(r, 40, n, 3);
  EXPECT_NEAR(mesh::SignedVolume(cyl), 0.5 * n * r * r * std::sin(2 * M_PI / n) * 40, 1e-9);
  EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(cyl)));
}

TEST(Topology, SameResultWithOneAndManyThreads) {
  const TriangleMesh m = testing::Torus(30, 8, 200, 100);
  mesh::MeshTopology a, b;
  double va = 0, vb = 0;
  testing::WithThreads(1, [&] {
    a = mesh::BuildTopology(m);
    va = mesh::SignedVolume(m);
  });
  testing::WithThreads(4, [&] {
    b = mesh::BuildTopology(m);
    vb = mesh::SignedVolume(m);
  });
  EXPECT_EQ(a.vertex_faces.items, b.vertex_faces.items);
  EXPECT_EQ(a.vertex_faces.offsets, b.vertex_faces.offsets);
  EXPECT_EQ(a.edges, b.edges);
  EXPECT_EQ(a.edge_faces.items, b.edge_faces.items);
  EXPECT_EQ(a.face_faces.items, b.face_faces.items);
  EXPECT_EQ(a.face_edges, b.face_edges);
  EXPECT_EQ(va, vb);  // bit-identical
  EXPECT_TRUE(mesh::IsWatertight(a));
  EXPECT_EQ(a.edges.size(), 3u * 200u * 100u);
}

// Two closed shells whose solids overlap are found (they gave 4.18 mm^3 for 8.47 as a
// reference); shells that only touch, disjoint ones, and a void (an inward shell inside a solid)
// are not overlaps.
TEST(Topology, OverlappingShells) {
  using testing::Box;
  auto overlap = [](const TriangleMesh& m) {
    return mesh::OverlappingShells(m, mesh::BuildTopology(m));
  };
  const TriangleMesh a = Box(Vec3(0, 0, 0), Vec3(10, 10, 10));
  EXPECT_EQ(overlap(a).first, -1);
  EXPECT_EQ(overlap(testing::Merge(a, Box(Vec3(5, 2, 2), Vec3(15, 8, 8)))),
            std::make_pair(0, 1));                                                    // crossing
  EXPECT_EQ(overlap(testing::Merge(a, Box(Vec3(2, 2, 2), Vec3(8, 8, 8)))).first, 0);  // nested
  EXPECT_EQ(overlap(testing::Merge(a, Box(Vec3(10, 0, 0), Vec3(20, 10, 10)))).first, -1);  // touch
  EXPECT_EQ(overlap(testing::Merge(a, Box(Vec3(12, 0, 0), Vec3(20, 10, 10)))).first, -1);
  TriangleMesh hollow = testing::Merge(a, Box(Vec3(2, 2, 2), Vec3(8, 8, 8)));
  for (size_t f = 12; f < hollow.faces.size(); ++f)
    std::swap(hollow.faces[f][1], hollow.faces[f][2]);
  EXPECT_EQ(overlap(hollow).first, -1);  // a void inside the solid
}

TEST(Summary, UnitsGuess) {
  EXPECT_EQ(mesh::GuessUnits(0.3).unit, "m");
  EXPECT_EQ(mesh::GuessUnits(150).unit, "mm");
  EXPECT_EQ(mesh::GuessUnits(8).unit, "inch or mm");
  EXPECT_EQ(mesh::GuessUnits(2e5).unit, "um");
}

}  // namespace
}  // namespace deltavol

namespace deltavol {
namespace {

// The mesh-only check (a sort of the half-edges) agrees with the topology's on closed, open,
// flipped, non-manifold, duplicated and degenerate meshes, and on a large sphere with 1 and 2
// threads.
TEST(Topology, WatertightFromTheMeshAloneAgreesWithTheTopology) {
  std::vector<TriangleMesh> cases;
  cases.push_back(testing::Box(Vec3(0, 0, 0), Vec3(1, 2, 3)));
  TriangleMesh open = cases[0];
  open.faces.pop_back();
  cases.push_back(open);
  TriangleMesh flipped = cases[0];
  std::swap(flipped.faces[3][0], flipped.faces[3][1]);
  cases.push_back(flipped);
  TriangleMesh doubled = cases[0];
  doubled.faces.push_back(doubled.faces[0]);  // edges shared by three faces
  cases.push_back(doubled);
  TriangleMesh degenerate = cases[0];
  degenerate.faces.push_back(Tri(0, 0, 1));
  cases.push_back(degenerate);
  cases.push_back(testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)),
                                 testing::Box(Vec3(3, 0, 0), Vec3(4, 1, 1))));
  cases.push_back(TriangleMesh{});
  const std::vector<bool> expected = {true, false, false, false, false, true, false};
  for (size_t k = 0; k < cases.size(); ++k) {
    EXPECT_EQ(mesh::IsWatertight(cases[k]), expected[k]) << "case " << k;
    if (!cases[k].faces.empty()) {
      EXPECT_EQ(mesh::IsWatertight(cases[k]), mesh::IsWatertight(mesh::BuildTopology(cases[k])))
          << "case " << k;
    }
  }
  const TriangleMesh sphere = testing::IcoSphere(Vec3(0, 0, 0), 5, 6);  // 81920 faces
  TriangleMesh holed = sphere;
  holed.faces.erase(holed.faces.begin() + 40000);
  for (int threads : {1, 2}) {
    testing::WithThreads(threads, [&] {
      EXPECT_TRUE(mesh::IsWatertight(sphere));
      EXPECT_FALSE(mesh::IsWatertight(holed));
    });
  }
}

}  // namespace
}  // namespace deltavol
