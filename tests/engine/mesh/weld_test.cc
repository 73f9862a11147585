#include "mesh/weld.h"

#include <gtest/gtest.h>

#include <random>

#include "support/shapes.h"

namespace deltavol {
namespace {

TEST(Weld, SoupOfABoxBecomesEightVertices) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(10, 20, 30));
  auto w = mesh::WeldMesh(testing::ToSoup(box));
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  EXPECT_EQ(w->mesh.vertices.size(), 8u);
  EXPECT_EQ(w->mesh.faces.size(), 12u);
  EXPECT_EQ(w->merged_vertices, 36u - 8u);
  EXPECT_EQ(w->degenerate_faces_removed, 0u);
  // Each output face has the same corner positions as the input face.
  for (size_t f = 0; f < 12; ++f) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(w->mesh.vertices[w->mesh.faces[f][k]], box.vertices[box.faces[f][k]]);
    }
  }
}

TEST(Weld, ToleranceMergesNearDuplicatesOnly) {
  TriangleMesh soup = testing::ToSoup(testing::IcoSphere(Vec3(0, 0, 0), 50, 2));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> jitter(-1e-6, 1e-6);  // far below 1e-6 * diag = 1e-4
  for (Vec3& v : soup.vertices) v += Vec3(jitter(rng), jitter(rng), jitter(rng));
  auto w = mesh::WeldMesh(soup);
  ASSERT_TRUE(w.ok());
  EXPECT_EQ(w->mesh.vertices.size(), 162u);  // 10 * 4^2 + 2
  EXPECT_EQ(w->mesh.faces.size(), 320u);
  mesh::WeldSettings exact;
  exact.relative_tolerance = 0;
  auto e = mesh::WeldMesh(soup, exact);
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->mesh.vertices.size(), soup.vertices.size());  // jittered copies stay apart
}

TEST(Weld, DegenerateAndDuplicateFacesAreRemovedAndCounted) {
  TriangleMesh m = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  m.faces.push_back(m.faces[3]);                                      // exact duplicate
  m.faces.emplace_back(m.faces[5][2], m.faces[5][0], m.faces[5][1]);  // rotated duplicate
  m.faces.emplace_back(m.faces[5][1], m.faces[5][0], m.faces[5][2]);  // flipped duplicate
  m.faces.emplace_back(0, 0, 1);                                      // repeated index
  m.vertices.push_back(Vec3(1, 1, 1) + Vec3(1e-9, 0, 0));             // merges with vertex 7
  m.faces.emplace_back(7, 8, 3);                                      // collapses after merge
  m.vertices.push_back(Vec3(5, 5, 5));                                // unreferenced
  auto w = mesh::WeldMesh(m);
  ASSERT_TRUE(w.ok());
  EXPECT_EQ(w->mesh.faces.size(), 12u);
  EXPECT_EQ(w->duplicate_faces_removed, 3u);
  EXPECT_EQ(w->degenerate_faces_removed, 2u);
  EXPECT_EQ(w->unreferenced_vertices, 1u);
  EXPECT_EQ(w->mesh.vertices.size(), 8u);
}

TEST(Weld, ZeroAreaFacesAreKeptAndCounted) {
  TriangleMesh m;
  m.vertices = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(2, 0, 0), Vec3(0, 1, 0)};
  m.faces = {Tri(0, 1, 2), Tri(0, 1, 3)};
  auto w = mesh::WeldMesh(m);
  ASSERT_TRUE(w.ok());
  EXPECT_EQ(w->mesh.faces.size(), 2u);
  EXPECT_EQ(w->zero_area_faces, 1u);
}

TEST(Weld, BadInput) {
  TriangleMesh m;
  m.vertices = {Vec3(0, 0, 0)};
  m.faces = {Tri(0, 1, 2)};
  EXPECT_EQ(mesh::WeldMesh(m).status().code(), StatusCode::kInvalidArgument);
  mesh::WeldSettings s;
  s.relative_tolerance = -1;
  EXPECT_FALSE(mesh::WeldMesh(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)), s).ok());
}

TEST(Weld, SameResultWithOneAndManyThreads) {
  std::mt19937 rng(3);
  const TriangleMesh soup = testing::ToSoup(testing::Torus(40, 10, 120, 60));
  mesh::WeldResult one, many;
  testing::WithThreads(1, [&] { one = *mesh::WeldMesh(soup); });
  testing::WithThreads(4, [&] { many = *mesh::WeldMesh(soup); });
  EXPECT_EQ(one.mesh.vertices, many.mesh.vertices);
  EXPECT_EQ(one.mesh.faces, many.mesh.faces);
  EXPECT_EQ(one.mesh.vertices.size(), 120u * 60u);
}

}  // namespace
}  // namespace deltavol
