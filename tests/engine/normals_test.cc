#include <gtest/gtest.h>

#include "mesh/normals.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

TEST(Normals, SphereVertexNormalsAreRadial) {
  const Vec3 c(1, 2, 3);
  const TriangleMesh s = testing::IcoSphere(c, 5, 3);
  const mesh::MeshTopology t = mesh::BuildTopology(s);
  const auto vn = mesh::VertexNormals(s, t);
  const auto pn = mesh::ComputePseudoNormals(s, t);
  for (size_t v = 0; v < s.vertices.size(); ++v) {
    const Vec3 radial = (s.vertices[v] - c).normalized();
    EXPECT_GT(vn[v].dot(radial), 0.999);
    EXPECT_GT(pn.vertex[v].dot(radial), 0.999);
    EXPECT_NEAR(vn[v].norm(), 1.0, 1e-12);
  }
}

TEST(Normals, BoxCornerPseudoNormalIsTheDiagonal) {
  // Angle weighting makes a cube corner's pseudo-normal the diagonal, whatever the triangulation
  // (area weighting would not: faces are split differently at different corners).
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  const mesh::MeshTopology t = mesh::BuildTopology(box);
  const auto pn = mesh::ComputePseudoNormals(box, t);
  for (size_t v = 0; v < 8; ++v) {
    const Vec3 diag = (box.vertices[v] - Vec3(0.5, 0.5, 0.5)).normalized();
    EXPECT_NEAR(pn.vertex[v].dot(diag), 1.0, 1e-12) << "vertex " << v;
  }
  // Edge pseudo-normals: on a face diagonal the face normal, on a cube edge the bisector.
  for (size_t e = 0; e < t.edges.size(); ++e) {
    const Vec3 mid = 0.5 * (box.vertices[t.edges[e][0]] + box.vertices[t.edges[e][1]]);
    const Vec3 out = mid - Vec3(0.5, 0.5, 0.5);
    EXPECT_GT(pn.edge[e].dot(out), 0);
    EXPECT_NEAR(pn.edge[e].norm(), 1.0, 1e-12);
  }
}

}  // namespace
}  // namespace deltavol
