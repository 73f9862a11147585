#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstring>

#include "io/file_buffer.h"
#include "io/mesh_io.h"
#include "io/writers.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

using ::testing::HasSubstr;

std::string BinaryStl(uint32_t declared, uint32_t actual, const char* header = "test") {
  std::string s(80, ' ');
  std::memcpy(s.data(), header, std::strlen(header));
  s.append(reinterpret_cast<const char*>(&declared), 4);
  for (uint32_t i = 0; i < actual; ++i) {
    float f[12] = {0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0};
    f[3] = static_cast<float>(i);
    s.append(reinterpret_cast<const char*>(f), 48);
    s.append(2, '\0');
  }
  return s;
}

TEST(StlReader, BinaryRoundTrip) {
  const TriangleMesh box = testing::Box(Vec3(0, 0, 0), Vec3(1, 2, 3));
  auto r = io::ParseMesh(io::EncodeStlBinary(box), "box.stl");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->format, "stl-binary");
  EXPECT_TRUE(r->is_soup);
  ASSERT_EQ(r->mesh.faces.size(), 12u);
  ASSERT_EQ(r->mesh.vertices.size(), 36u);
  for (size_t f = 0; f < 12; ++f) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(r->mesh.vertices[r->mesh.faces[f][k]], box.vertices[box.faces[f][k]]);
    }
  }
}

TEST(StlReader, BinaryWhoseHeaderStartsWithSolid) {
  auto r = io::ParseMesh(BinaryStl(3, 3, "solid exported by CAD"), "part.stl");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->format, "stl-binary");
  EXPECT_EQ(r->mesh.faces.size(), 3u);
}

TEST(StlReader, AsciiRoundTripAndPolygonFan) {
  const TriangleMesh box = testing::Box(Vec3(-1, -1, -1), Vec3(1, 1, 1));
  auto r = io::ParseMesh(io::EncodeStlAscii(box), "box.stl");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->format, "stl-ascii");
  EXPECT_EQ(r->mesh.faces.size(), 12u);
  const std::string quad =
      "solid q\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\n"
      "vertex 0 1 0\nendloop\nendfacet\nendsolid q\n";
  auto q = io::ParseMesh(quad, "q.stl");
  ASSERT_TRUE(q.ok()) << q.status().ToString();
  EXPECT_EQ(q->mesh.faces.size(), 2u);
}

TEST(StlReader, LyingTriangleCountIsRejectedBeforeAllocation) {
  // 84 bytes claiming 4294967295 triangles; limits raised so only the size check can stop it.
  io::ReadSettings s;
  s.max_triangles = UINT64_MAX;
  const std::string data = BinaryStl(0xffffffffu, 0);
  ASSERT_EQ(data.size(), 84u);
  auto r = io::ParseMesh(data, "liar.stl", s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("liar.stl"));
  EXPECT_THAT(r.status().message(), HasSubstr("4294967295"));
  EXPECT_THAT(r.status().message(), HasSubstr("truncated"));
}

TEST(StlReader, TruncatedBinary) {
  std::string data = BinaryStl(10, 10);
  data.resize(data.size() - 7);
  auto r = io::ParseMesh(data, "cut.stl");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("declares 10 triangles"));
}

TEST(StlReader, TrailingBytesAreAWarning) {
  std::string data = BinaryStl(2, 2) + "xxxx";
  auto r = io::ParseMesh(data, "pad.stl");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->mesh.faces.size(), 2u);
  ASSERT_EQ(r->warnings.size(), 1u);
  EXPECT_THAT(r->warnings[0], HasSubstr("4 trailing bytes"));
}

TEST(StlReader, NanCoordinateNamesTriangleAndOffset) {
  std::string data = BinaryStl(3, 3);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&data[84 + 50 * 2 + 12 + 4], &nan, 4);
  auto r = io::ParseMesh(data, "nan.stl");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("triangle 2"));
  EXPECT_THAT(r.status().message(), HasSubstr("byte 184"));
}

TEST(StlReader, TriangleLimit) {
  io::ReadSettings s;
  s.max_triangles = 2;
  auto r = io::ParseMesh(BinaryStl(3, 3), "big.stl", s);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("over the limit"));
}

TEST(StlReader, AsciiErrorsNameTheLine) {
  const std::string bad =
      "solid x\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 zero 0\n";
  auto r = io::ParseMesh(bad, "bad.stl");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("line 5"));
  EXPECT_THAT(r.status().message(), HasSubstr("zero"));
  auto t = io::ParseMesh("solid x\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n", "t.stl");
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(t.status().message(), HasSubstr("end of file"));
  auto n = io::ParseMesh(
      "solid x\nfacet normal 0 0 1\nouter loop\nvertex nan 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
      "endloop\nendfacet\nendsolid\n",
      "n.stl");
  ASSERT_FALSE(n.ok());
  EXPECT_THAT(n.status().message(), HasSubstr("line 4"));
}

TEST(StlReader, TooShortAndEmpty) {
  auto r = io::ParseMesh(std::string(40, 'x'), "short.stl");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("too short"));
  auto e = io::ParseMesh("", "empty.stl");
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(e.status().message(), HasSubstr("empty"));
}

TEST(FileBuffer, SizeLimitAndMissingFile) {
  const std::string path = testing::TempPath("limit.stl");
  ASSERT_TRUE(io::WriteFileAtomic(path, BinaryStl(2, 2)).ok());
  io::ReadSettings s;
  s.max_file_bytes = 100;
  auto r = io::ReadMesh(path, s);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("over the limit of 100 bytes"));
  auto m = io::ReadMesh(testing::TempPath("does-not-exist.stl"));
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().code(), StatusCode::kNotFound);
  auto ok = io::ReadMesh(path);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(ok->mesh.faces.size(), 2u);
}

TEST(MeshFormat, UnknownFormatIsAnError) {
  auto r = io::ParseMesh("hello world", "notes.txt");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("unknown mesh format"));
  EXPECT_FALSE(io::MeshFormatFromName("step").ok());
}

}  // namespace
}  // namespace deltavol
