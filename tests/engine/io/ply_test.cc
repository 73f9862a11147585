#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <bit>
#include <cstring>

#include "io/cloud_io.h"
#include "io/mesh_io.h"

namespace deltavol {
namespace {

using ::testing::HasSubstr;

template <typename T>
void Put(std::string* s, T v, bool big) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big != (std::endian::native == std::endian::big)) std::reverse(b, b + sizeof(T));
  s->append(b, sizeof(T));
}

// A unit square (4 vertices, one quad face) with an extra vertex property and face property.
template <typename Coord, typename Count, typename Index>
std::string SquarePly(bool big, const char* coord, const char* count, const char* index) {
  std::string s = std::string("ply\nformat ") +
                  (big ? "binary_big_endian" : "binary_little_endian") +
                  " 1.0\ncomment test\nelement vertex 4\nproperty " + coord + " x\nproperty " +
                  coord + " y\nproperty " + coord + " z\nproperty uchar intensity\n" +
                  "element face 1\nproperty uchar flags\nproperty list " + count + " " + index +
                  " vertex_indices\nend_header\n";
  const double xy[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  for (const auto& p : xy) {
    Put<Coord>(&s, static_cast<Coord>(p[0]), big);
    Put<Coord>(&s, static_cast<Coord>(p[1]), big);
    Put<Coord>(&s, static_cast<Coord>(2.5), big);
    Put<uint8_t>(&s, 7, big);
  }
  Put<uint8_t>(&s, 1, big);
  Put<Count>(&s, 4, big);
  for (int i = 0; i < 4; ++i) Put<Index>(&s, static_cast<Index>(i), big);
  return s;
}

void ExpectSquare(const io::MeshReadResult& r) {
  ASSERT_EQ(r.mesh.vertices.size(), 4u);
  ASSERT_EQ(r.mesh.faces.size(), 2u);
  EXPECT_EQ(r.mesh.vertices[2], Vec3(1, 1, 2.5));
  EXPECT_EQ(r.mesh.faces[0], Tri(0, 1, 2));
  EXPECT_EQ(r.mesh.faces[1], Tri(0, 2, 3));
}

TEST(PlyReader, BinaryLittleAndBigEndianAnyTypes) {
  {
    auto r =
        io::ParseMesh(SquarePly<float, uint8_t, int32_t>(false, "float", "uchar", "int"), "a.ply");
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->format, "ply-binary-le");
    ExpectSquare(*r);
  }
  {
    auto r = io::ParseMesh(SquarePly<double, uint16_t, uint32_t>(true, "double", "ushort", "uint"),
                           "b.ply");
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->format, "ply-binary-be");
    ExpectSquare(*r);
  }
  {
    auto r = io::ParseMesh(SquarePly<float, int32_t, uint16_t>(true, "float32", "int", "uint16"),
                           "c.ply");
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    ExpectSquare(*r);
  }
}

TEST(PlyReader, Ascii) {
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
      "property float z\nproperty uchar red\nelement face 1\nproperty list uchar int "
      "vertex_index\nend_header\n0 0 2.5 1\n1 0 2.5 1\n1 1 2.5 1\n0 1 2.5 1\n4 0 1 2 3\n";
  auto r = io::ParseMesh(ply, "a.ply");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->format, "ply-ascii");
  ExpectSquare(*r);
}

TEST(PlyReader, LyingVertexCountIsRejectedBeforeAllocation) {
  io::ReadSettings s;
  s.max_points = UINT64_MAX;
  const std::string ply =
      "ply\nformat binary_little_endian 1.0\nelement vertex 4294967295\nproperty float x\n"
      "property float y\nproperty float z\nend_header\n";
  auto r = io::ParsePointCloud(ply, "liar.ply", s);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("4294967295"));
  EXPECT_THAT(r.status().message(), HasSubstr("truncated or lying"));
  auto m = io::ParseMesh(ply, "liar.ply", s);
  ASSERT_FALSE(m.ok());
}

// A header of ~150 bytes must not make the reader allocate gigabytes: run it in a child process
// whose address space is capped at 1 GiB (a 100M-vertex allocation would need 2.4 GB).
int ParseLyingHeaderUnderMemoryCap() {
  struct rlimit lim;
  lim.rlim_cur = lim.rlim_max = 1ull << 30;
  setrlimit(RLIMIT_AS, &lim);
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 99999999\nproperty double x\n"
      "property double y\nproperty double z\nelement face 99999999\n"
      "property list uchar int vertex_indices\nend_header\n0 0 0\n";
  auto r = io::ParseMesh(ply, "liar.ply");
  return !r.ok() && r.status().message().find("lying") != std::string::npos ? 0 : 1;
}

TEST(PlyReaderDeathTest, NoHugeAllocationUnderMemoryCap) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "ASan's shadow memory needs far more address space than the 1 GiB cap";
#endif
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(std::exit(ParseLyingHeaderUnderMemoryCap()), ::testing::ExitedWithCode(0), "");
}

TEST(PlyReader, TruncatedData) {
  std::string ply = SquarePly<float, uint8_t, int32_t>(false, "float", "uchar", "int");
  ply.resize(ply.size() - 3);
  auto r = io::ParseMesh(ply, "cut.ply");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("cut.ply"));
  EXPECT_THAT(r.status().message(), HasSubstr("byte"));
}

TEST(PlyReader, IndexOutOfRange) {
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n";
  auto r = io::ParseMesh(ply, "oob.ply");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("references vertex 3"));
  EXPECT_THAT(r.status().message(), HasSubstr("line 13"));
  // Found by fuzz_mesh_ply: an index beyond any integer was converted to one for the message
  // (undefined behaviour); it is now named as written.
  auto huge = io::ParseMesh(
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n3 0 1 3.7777e24\n",
      "oob.ply");
  ASSERT_FALSE(huge.ok());
  EXPECT_THAT(huge.status().message(), HasSubstr("references vertex 3.7777e+24"));
}

TEST(PlyReader, NanAndHeaderErrors) {
  const std::string nan =
      "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n0 0 0\n1 nan 0\n";
  auto r = io::ParsePointCloud(nan, "nan.ply");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("vertex 1"));
  io::ReadSettings skip;
  skip.skip_invalid_points = true;
  auto s = io::ParsePointCloud(nan, "nan.ply", skip);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->cloud.size(), 1u);
  EXPECT_EQ(s->skipped_invalid, 1u);

  auto no_end = io::ParsePointCloud("ply\nformat ascii 1.0\nelement vertex 1\n", "h.ply");
  ASSERT_FALSE(no_end.ok());
  EXPECT_THAT(no_end.status().message(), HasSubstr("end_header"));
  auto bad_type = io::ParsePointCloud(
      "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "t.ply");
  ASSERT_FALSE(bad_type.ok());
  EXPECT_THAT(bad_type.status().message(), HasSubstr("line 4"));
  auto no_xyz = io::ParsePointCloud(
      "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n", "x.ply");
  ASSERT_FALSE(no_xyz.ok());
  EXPECT_THAT(no_xyz.status().message(), HasSubstr("x, y and z"));
}

// Found by fuzz_mesh_ply: an element without properties declared 2.7e13 times took its count
// in empty loop turns (hours), and a second 'vertex' element silently replaced the first.
TEST(PlyReader, PropertylessElementsAndDuplicateElementsAnswerAtOnce) {
  const std::string tail =
      "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  auto empty = io::ParseMesh("ply\nformat ascii 1.0\nelement marker 9223372036854775807\n" + tail,
                             "marker.ply");
  ASSERT_TRUE(empty.ok()) << empty.status().ToString();
  EXPECT_EQ(empty->mesh.faces.size(), 1u);
  auto twice =
      io::ParseMesh("ply\nformat ascii 1.0\nelement vertex 26666666000000\n" + tail, "twice.ply");
  ASSERT_FALSE(twice.ok());
  EXPECT_THAT(twice.status().message(), HasSubstr("element 'vertex' declared twice"));
  EXPECT_THAT(twice.status().message(), HasSubstr("line 4"));
}

// Found by fuzz_mesh_ply: an ASCII list length of 4.4e55 overflowed its conversion to an integer
// (undefined behaviour); NaN and 2.5 are no lengths either.
TEST(PlyReader, AListLengthThatIsNoCountIsRefused) {
  for (const char* count : {"4.4e55", "nan", "2.5", "-1"}) {
    const std::string ply =
        std::string(
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n0 1 0\n") +
        count + " 0 1 2\n";
    auto r = io::ParseMesh(ply, "len.ply");
    ASSERT_FALSE(r.ok()) << count;
    EXPECT_THAT(r.status().message(), HasSubstr("bad list length in element 'face'")) << count;
    EXPECT_THAT(r.status().message(), HasSubstr("line 13")) << count;
  }
}

TEST(PlyReader, CloudIgnoresExtraPropertiesAndFaces) {
  auto r = io::ParsePointCloud(SquarePly<float, uint8_t, int32_t>(false, "float", "uchar", "int"),
                               "scan.ply");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->cloud.size(), 4u);
  EXPECT_EQ(r->cloud.points[3], Vec3(0, 1, 2.5));
}

}  // namespace
}  // namespace deltavol
