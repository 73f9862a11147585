#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>

#include "io/cloud_io.h"

namespace deltavol {
namespace {

using ::testing::HasSubstr;

TEST(XyzReader, HeaderLinesCommasAndExtraColumns) {
  auto csv = io::ParsePointCloud("X,Y,Z,Intensity\n1,2,3,0.5\n4.5,5,6e1,0.25\n", "scan.csv");
  ASSERT_TRUE(csv.ok()) << csv.status().ToString();
  ASSERT_EQ(csv->cloud.size(), 2u);
  EXPECT_EQ(csv->cloud.points[1], Vec3(4.5, 5, 60));
  ASSERT_EQ(csv->warnings.size(), 1u);

  // PTS: a point count line, then x y z intensity r g b.
  auto pts = io::ParsePointCloud("2\n1 2 3 -1024 10 20 30\n-1 -2 -3 5 1 2 3\n", "scan.pts");
  ASSERT_TRUE(pts.ok()) << pts.status().ToString();
  ASSERT_EQ(pts->cloud.size(), 2u);
  EXPECT_EQ(pts->cloud.points[1], Vec3(-1, -2, -3));

  auto xyz = io::ParsePointCloud("# comment\n\n  1\t2 3\r\n+4 5 6\n// also comment\n", "s.xyz");
  ASSERT_TRUE(xyz.ok()) << xyz.status().ToString();
  ASSERT_EQ(xyz->cloud.size(), 2u);
  EXPECT_EQ(xyz->cloud.points[1], Vec3(4, 5, 6));
}

TEST(XyzReader, MalformedDataLineNamesTheLine) {
  auto r = io::ParsePointCloud("1 2 3\n4 5 6\n7 8\n", "s.xyz");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("s.xyz"));
  EXPECT_THAT(r.status().message(), HasSubstr("line 3"));
  auto n = io::ParsePointCloud("1 2 3\nnan 5 6\n", "s.asc");
  ASSERT_FALSE(n.ok());
  EXPECT_THAT(n.status().message(), HasSubstr("line 2"));
  EXPECT_THAT(n.status().message(), HasSubstr("NaN"));
  auto text = io::ParsePointCloud("this is not\na point cloud\n", "notes.txt");
  ASSERT_TRUE(text.ok());  // only header lines: an empty cloud, which callers reject
  EXPECT_EQ(text->cloud.size(), 0u);
}

TEST(XyzReader, PointLimit) {
  io::ReadSettings s;
  s.max_points = 2;
  auto r = io::ParsePointCloud("1 2 3\n4 5 6\n7 8 9\n", "s.xyz", s);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("more than 2 points"));
}

std::string PcdHeader(const std::string& data, uint64_t points, const std::string& extra = "") {
  return "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb" + extra +
         "\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH " + std::to_string(points) +
         "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + std::to_string(points) + "\nDATA " +
         data + "\n";
}

TEST(PcdReader, AsciiAndBinary) {
  auto a = io::ParsePointCloud(PcdHeader("ascii", 2) + "1 2 3 0\n4 5 6 77\n", "s.pcd");
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_EQ(a->format, "pcd-ascii");
  ASSERT_EQ(a->cloud.size(), 2u);
  EXPECT_EQ(a->cloud.points[1], Vec3(4, 5, 6));

  std::string bin = PcdHeader("binary", 2);
  const float p[2][3] = {{1.5f, 2, 3}, {-4, 5, 6.25f}};
  for (const auto& q : p) {
    bin.append(reinterpret_cast<const char*>(q), 12);
    const uint32_t rgb = 0xff00ff;
    bin.append(reinterpret_cast<const char*>(&rgb), 4);
  }
  auto b = io::ParsePointCloud(bin, "s.pcd");
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b->format, "pcd-binary");
  ASSERT_EQ(b->cloud.size(), 2u);
  EXPECT_EQ(b->cloud.points[1], Vec3(-4, 5, 6.25));
}

TEST(PcdReader, LyingCountCompressedAndNan) {
  auto liar = io::ParsePointCloud(PcdHeader("binary", 4000000000ull) + "abcd", "liar.pcd");
  ASSERT_FALSE(liar.ok());
  EXPECT_THAT(liar.status().message(), HasSubstr("4000000000"));
  io::ReadSettings big;
  big.max_points = UINT64_MAX;
  auto liar2 = io::ParsePointCloud(PcdHeader("binary", 4000000000ull) + "abcd", "liar.pcd", big);
  ASSERT_FALSE(liar2.ok());
  EXPECT_THAT(liar2.status().message(), HasSubstr("truncated or lying"));

  auto lzf = io::ParsePointCloud(PcdHeader("binary_compressed", 1) + "xxxx", "c.pcd");
  ASSERT_FALSE(lzf.ok());
  EXPECT_THAT(lzf.status().message(), HasSubstr("binary_compressed"));

  const std::string organised = PcdHeader("ascii", 3) + "1 2 3 0\nnan nan nan 0\n4 5 6 0\n";
  auto nan = io::ParsePointCloud(organised, "o.pcd");
  ASSERT_FALSE(nan.ok());
  EXPECT_THAT(nan.status().message(), HasSubstr("skip-invalid-points"));
  io::ReadSettings skip;
  skip.skip_invalid_points = true;
  auto ok = io::ParsePointCloud(organised, "o.pcd", skip);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(ok->cloud.size(), 2u);
  EXPECT_EQ(ok->skipped_invalid, 1u);

  auto short_ascii = io::ParsePointCloud(PcdHeader("ascii", 3) + "1 2 3 0\n", "s.pcd");
  ASSERT_FALSE(short_ascii.ok());
}

// POINTS, WIDTH x HEIGHT and the data must agree (they were accepted silently, the extra points
// dropped): a header that disagrees with itself, and more data than it declares, in ascii and
// binary.
TEST(PcdReader, HeaderCountsThatDisagreeWithTheDataAreRefused) {
  std::string h = PcdHeader("ascii", 2);
  h.replace(h.find("WIDTH 2"), 7, "WIDTH 3");
  auto self = io::ParsePointCloud(h + "1 2 3 0\n4 5 6 0\n", "w.pcd");
  ASSERT_FALSE(self.ok());
  EXPECT_THAT(self.status().message(), HasSubstr("disagrees with WIDTH x HEIGHT"));

  auto more_ascii = io::ParsePointCloud(PcdHeader("ascii", 1) + "1 2 3 0\n4 5 6 0\n\n", "m.pcd");
  ASSERT_FALSE(more_ascii.ok());
  EXPECT_THAT(more_ascii.status().message(), HasSubstr("data after the 1 points"));
  // Trailing blank lines are no data.
  EXPECT_TRUE(io::ParsePointCloud(PcdHeader("ascii", 1) + "1 2 3 0\n\n\n", "b.pcd").ok());

  std::string bin = PcdHeader("binary", 1);
  const float p[2][4] = {{1, 2, 3, 0}, {4, 5, 6, 0}};
  bin.append(reinterpret_cast<const char*>(p), sizeof p);
  auto more_binary = io::ParsePointCloud(bin, "m.pcd");
  ASSERT_FALSE(more_binary.ok());
  EXPECT_THAT(more_binary.status().message(), HasSubstr("2 points' worth"));
}

TEST(CloudFormat, DetectionAndUnknown) {
  auto r = io::ParsePointCloud(PcdHeader("ascii", 1) + "1 2 3 4\n", "noext");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->format, "pcd-ascii");
  auto bin = io::ParsePointCloud(std::string("\0\1\2\3", 4), "blob");
  ASSERT_FALSE(bin.ok());
  EXPECT_THAT(bin.status().message(), HasSubstr("unknown point cloud format"));
  EXPECT_FALSE(io::CloudFormatFromName("e57").ok());
}

}  // namespace
}  // namespace deltavol
