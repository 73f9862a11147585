#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "io/mesh_io.h"

namespace deltavol {
namespace {

using ::testing::HasSubstr;

TEST(ObjReader, PolygonsNegativeIndicesAndIgnoredRecords) {
  const std::string obj =
      "# a quad and a triangle\nmtllib x.mtl\no part\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\n"
      "vt 0 0\nvn 0 0 1\ns off\nf 1/1/1 2/1/1 3//1 4\nv 0 0 1\nf -1 -5 -4\n";
  auto r = io::ParseMesh(obj, "part.obj");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->format, "obj");
  EXPECT_FALSE(r->is_soup);
  ASSERT_EQ(r->mesh.vertices.size(), 5u);
  ASSERT_EQ(r->mesh.faces.size(), 3u);
  EXPECT_EQ(r->mesh.faces[0], Tri(0, 1, 2));
  EXPECT_EQ(r->mesh.faces[1], Tri(0, 2, 3));
  EXPECT_EQ(r->mesh.faces[2], Tri(4, 0, 1));
}

TEST(ObjReader, IndexOutOfRangeNamesTheLine) {
  auto r = io::ParseMesh("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n", "bad.obj");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("line 5"));
  EXPECT_THAT(r.status().message(), HasSubstr("out of range"));
  auto neg = io::ParseMesh("v 0 0 0\nf -1 -2 -3\n", "neg.obj");
  ASSERT_FALSE(neg.ok());
  EXPECT_THAT(neg.status().message(), HasSubstr("before the first vertex"));
  auto zero = io::ParseMesh("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 0 1 2\n", "zero.obj");
  ASSERT_FALSE(zero.ok());
  EXPECT_THAT(zero.status().message(), HasSubstr("bad face index"));
}

TEST(ObjReader, BadNumbersAndNan) {
  auto r = io::ParseMesh("v 0 0 0\nv 1 x 0\n", "x.obj");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("line 2"));
  auto n = io::ParseMesh("v 0 0 0\nv 1 inf 0\n", "inf.obj");
  ASSERT_FALSE(n.ok());
  EXPECT_THAT(n.status().message(), HasSubstr("NaN or infinite"));
  auto e = io::ParseMesh("# nothing\n", "e.obj");
  ASSERT_FALSE(e.ok());
}

TEST(ObjReader, CrLfLineEnds) {
  auto r = io::ParseMesh("v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n", "crlf.obj");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->mesh.faces.size(), 1u);
}

}  // namespace
}  // namespace deltavol
