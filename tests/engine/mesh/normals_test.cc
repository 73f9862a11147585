#include "mesh/normals.h"

#include <gtest/gtest.h>

#include <cmath>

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

TEST(Normals, CornerNormalsBlendMildEdgesOnly) {
  // A box: every edge is sharp (90 degrees), so each corner keeps its face's own normal.
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(1, 2, 3));
  const auto fn = mesh::FaceNormals(box);
  const auto cn = mesh::CornerNormals(box, mesh::BuildTopology(box), 30);
  for (size_t f = 0; f < box.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(cn[f][k].dot(fn[f]), 1.0, 1e-12);
  }
  // A faceted cylinder (strips turning by 10 degrees): at a side vertex the corner normal is the
  // radial direction (the strips' normals are off by 5 degrees), and the caps do not blend in.
  const TriangleMesh cyl = testing::Cylinder(10, 20, 36, 1);
  const auto cfn = mesh::FaceNormals(cyl);
  const auto ccn = mesh::CornerNormals(cyl, mesh::BuildTopology(cyl), 30);
  int side_corners = 0;
  for (size_t f = 0; f < cyl.faces.size(); ++f) {
    if (std::abs(cfn[f].z()) > 0.5) continue;  // a cap face
    for (int k = 0; k < 3; ++k) {
      const Vec3& p = cyl.vertices[cyl.faces[f][k]];
      const Vec3 radial = Vec3(p.x(), p.y(), 0).normalized();
      EXPECT_GT(ccn[f][k].dot(radial), std::cos(0.1 * M_PI / 180)) << "face " << f;
      EXPECT_NEAR(ccn[f][k].z(), 0.0, 1e-12);
      ++side_corners;
    }
    const Vec3& p0 = cyl.vertices[cyl.faces[f][0]];
    EXPECT_LT(cfn[f].dot(Vec3(p0.x(), p0.y(), 0).normalized()), std::cos(4 * M_PI / 180));
  }
  EXPECT_GT(side_corners, 0);
}

}  // namespace
}  // namespace deltavol
