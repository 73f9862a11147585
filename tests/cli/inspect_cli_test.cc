// End-to-end tests of the `deltavol` binary: exit codes, text and JSON output.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "cli/cli_support.h"
#include "io/file_buffer.h"
#include "io/writers.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

using ::testing::HasSubstr;

using testing::CliRun;
using testing::Deltavol;

TEST(InspectCli, MeshAndScanAsJson) {
  const std::string mesh = testing::TempPath("cube.stl"), scan = testing::TempPath("cube.xyz");
  ASSERT_TRUE(io::WriteStlBinary(mesh, testing::Box(Vec3(0, 0, 0), Vec3(20, 20, 20))).ok());
  // Points 0.5 mm outside the top face and 0.25 mm inside the bottom face.
  std::string xyz = "x y z\n";
  for (int i = 1; i < 10; ++i) {
    xyz += std::to_string(2 * i) + " 10 20.5\n";
    xyz += std::to_string(2 * i) + " 10 0.25\n";
  }
  ASSERT_TRUE(io::WriteFileAtomic(scan, xyz).ok());
  const CliRun r = Deltavol("inspect --json --mesh " + mesh + " --scan " + scan);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("\"watertight\": true"));
  EXPECT_THAT(r.out, HasSubstr("\"triangles\": 12"));
  EXPECT_THAT(r.out, HasSubstr("\"vertices\": 8"));
  EXPECT_THAT(r.out, HasSubstr("\"volume_mm3\": 8000"));
  EXPECT_THAT(r.out, HasSubstr("\"points\": 18"));
  EXPECT_THAT(r.out, HasSubstr("\"max_mm\": 0.5"));
  EXPECT_THAT(r.out, HasSubstr("\"min_mm\": -0.25"));
  EXPECT_THAT(r.out, HasSubstr("\"mean_mm\": 0.125"));
}

TEST(InspectCli, TextOutput) {
  const std::string mesh = testing::TempPath("sphere.ply");
  ASSERT_TRUE(io::WritePlyMesh(mesh, testing::IcoSphere(Vec3(0, 0, 0), 25, 3)).ok());
  const CliRun r = Deltavol("inspect --mesh " + mesh);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("watertight:  yes"));
  EXPECT_THAT(r.out, HasSubstr("1280 triangles"));
  EXPECT_THAT(r.out, HasSubstr("units guess: mm"));
}

TEST(InspectCli, BadInputExitsWithTwoAndNamesTheProblem) {
  const std::string liar = testing::TempPath("liar.stl");
  std::string bytes(80, ' ');
  const uint32_t n = 0xffffffffu;
  bytes.append(reinterpret_cast<const char*>(&n), 4);
  ASSERT_TRUE(io::WriteFileAtomic(liar, bytes).ok());
  CliRun r = Deltavol("inspect --mesh " + liar);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("liar.stl"));
  EXPECT_THAT(r.out, HasSubstr("4294967295"));

  r = Deltavol("inspect --mesh " + testing::TempPath("missing.stl"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("no such file"));

  r = Deltavol("inspect --mesh x.stl --bogus");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unknown option --bogus"));

  r = Deltavol("inspect");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--mesh is required"));

  // Stray operands, single-dash options and a value left out are errors, not ignored.
  r = Deltavol("inspect --mesh x.stl stray");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unexpected operand stray"));
  r = Deltavol("run -o x");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unknown option -o; unexpected operand x"));
  r = Deltavol("run --mesh x.stl --scan y.ply --out");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--out needs a value"));
  r = Deltavol("get job-1 job-2");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unexpected operand job-2 (it takes at most 1"));
  r = Deltavol("get");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("usage: deltavol get JOB_ID"));

  const std::string mesh = testing::TempPath("ok.stl"), empty = testing::TempPath("empty.xyz");
  ASSERT_TRUE(io::WriteStlBinary(mesh, testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1))).ok());
  // A switch given a value means that value ("--json=false" is off), and nothing else.
  r = Deltavol("inspect --mesh " + mesh + " --json=false");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.stdout_text, HasSubstr("mesh: "));
  r = Deltavol("inspect --mesh " + mesh + " --json=maybe");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--json"));
  ASSERT_TRUE(io::WriteFileAtomic(empty, "# no points\n").ok());
  r = Deltavol("inspect --mesh " + mesh + " --scan " + empty);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("no points"));

  r = Deltavol("frobnicate");
  EXPECT_EQ(r.exit_code, 2);
}

TEST(InspectCli, HelpAndVersion) {
  CliRun r = Deltavol("inspect --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr("Exit codes"));
  r = Deltavol("--help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr("inspect"));
}

}  // namespace
}  // namespace deltavol
