#include "io/writers.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include "io/cloud_io.h"
#include "io/file_buffer.h"
#include "io/mesh_io.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

void ExpectSameGeometry(const TriangleMesh& a, const TriangleMesh& b, double tol) {
  ASSERT_EQ(a.faces.size(), b.faces.size());
  for (size_t f = 0; f < a.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_LE((a.vertices[a.faces[f][k]] - b.vertices[b.faces[f][k]]).norm(), tol);
    }
  }
}

TEST(Writers, MeshRoundTripsThroughEveryFormat) {
  const TriangleMesh sphere = testing::IcoSphere(Vec3(10, -5, 3), 7.5, 2);
  const std::string stl = testing::TempPath("s.stl"), astl = testing::TempPath("s_ascii.stl"),
                    ply = testing::TempPath("s.ply");
  ASSERT_TRUE(io::WriteStlBinary(stl, sphere).ok());
  ASSERT_TRUE(io::WriteStlAscii(astl, sphere).ok());
  ASSERT_TRUE(io::WritePlyMesh(ply, sphere).ok());
  for (const std::string& path : {stl, astl, ply}) {
    auto r = io::ReadMesh(path);
    ASSERT_TRUE(r.ok()) << path << ": " << r.status().ToString();
    ExpectSameGeometry(sphere, r->mesh, 1e-5);  // float32 storage
  }
}

TEST(Writers, PointCloudWithScalarAndColour) {
  PointCloud c;
  c.points = {Vec3(1, 2, 3), Vec3(-1, 0.5, 9)};
  io::PointCloudAttributes attr;
  attr.scalar = {0.25, -1.5};
  attr.scalar_name = "distance";
  attr.rgb = {{255, 0, 0}, {0, 0, 255}};
  const std::string path = testing::TempPath("c.ply");
  ASSERT_TRUE(io::WritePlyPoints(path, c, attr).ok());
  auto r = io::ReadPointCloud(path);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->cloud.size(), 2u);
  EXPECT_EQ(r->cloud.points[1], Vec3(-1, 0.5, 9));
  auto bytes = io::ReadFile(path, 1 << 20);
  ASSERT_TRUE(bytes.ok());
  EXPECT_NE(bytes->view().find("property float distance"), std::string::npos);
  EXPECT_NE(bytes->view().find("property uchar red"), std::string::npos);

  attr.scalar.pop_back();
  EXPECT_EQ(io::WritePlyPoints(path, c, attr).code(), StatusCode::kInvalidArgument);
}

TEST(Writers, BinaryStlHeaderNeverStartsWithSolid) {
  const std::string bytes =
      io::EncodeStlBinary(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)), "solid x");
  EXPECT_NE(bytes.substr(0, 5), "solid");
  EXPECT_EQ(bytes.size(), 84u + 50u * 12u);
}

// A FIFO (or a directory) given as input is refused at once, not read: opening a FIFO waited
// for a writer forever.
TEST(ReadFile, AFifoOrADirectoryIsNotARegularFile) {
  const std::string fifo = testing::TempPath("input.fifo");
  ::unlink(fifo.c_str());
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  for (const std::string& path : {fifo, testing::TempPath("")}) {
    auto r = io::ReadFile(path, 1 << 20);
    ASSERT_FALSE(r.ok()) << path;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("not a regular file"), std::string::npos)
        << r.status().message();
  }
  ::unlink(fifo.c_str());
}

TEST(Writers, UnwritableDirectoryIsAnError) {
  const Status st =
      io::WriteStlBinary("/nonexistent-dir/x.stl", testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)));
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("/nonexistent-dir/x.stl"), std::string::npos);
}

}  // namespace
}  // namespace deltavol
