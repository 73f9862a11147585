// `deltavol synth` + `deltavol run` end to end, through the binary.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "cli/cli_support.h"
#include "common/json_value.h"
#include "io/file_buffer.h"
#include "io/mesh_io.h"
#include "io/writers.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

using testing::Deltavol;
using ::testing::HasSubstr;

JsonValue ReadJson(const std::string& path) {
  auto text = io::ReadFile(path, 1 << 26);
  EXPECT_TRUE(text.ok()) << path;
  auto v = ParseJson(text->view());
  EXPECT_TRUE(v.ok()) << v.status().ToString();
  return *v;
}

TEST(RunCli, SynthThenRunWritesShellsAndReport) {
  const std::string dir = testing::TempPath("case-box");
  auto r = Deltavol(
      "synth --part box --size-mm 30 --max-edge-mm 0.5 --spacing-mm 0.25 --seed 4 "
      "--out " +
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string out = dir + "/result";
  r = Deltavol("run --mesh " + dir + "/ref.stl --scan " + dir + "/scan.ply --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const JsonValue report = ReadJson(out + "/report.json");
  const JsonValue gt = ReadJson(dir + "/gt.json");
  const double truth = gt.Find("delta_volume_vs_ref_mm3")->as_number();
  const double total = report.Find("total_volume_mm3")->as_number();
  EXPECT_NEAR(total, truth, 0.01 * truth);
  const auto& regions = report.Find("regions")->items();
  ASSERT_EQ(regions.size(), 1u);
  EXPECT_TRUE(regions[0].Find("closed")->as_bool());
  EXPECT_EQ(regions[0].Find("file")->as_string(), "region-0.stl");
  const auto* T = report.Path({"registration", "T_mesh_scan"});
  ASSERT_TRUE(T && T->items().size() == 4 && T->items()[0].items().size() == 4);
  EXPECT_TRUE(report.Path({"registration", "converged"})->as_bool());
  EXPECT_EQ(report.Path({"settings", "damage", "threshold_mm"})->as_number(), 0);  // automatic
  EXPECT_NEAR(report.Path({"segmentation", "noise_sigma_mm"})->as_number(), 0.02, 0.01);
  for (const char* stage : {"preprocess", "registration", "segmentation", "offset_and_volume"}) {
    EXPECT_NE(report.Path({"timings_s", stage}), nullptr) << stage;
  }
  // Sub-stages: the registration's parts always, and each a time within its stage's.
  const double registration = report.Path({"timings_s", "registration"})->as_number();
  for (const char* part : {"registration.global", "registration.fine", "registration.final"}) {
    const JsonValue* t = report.Path({"substages_s", part});
    ASSERT_NE(t, nullptr) << part;
    EXPECT_GE(t->as_number(), 0) << part;
    EXPECT_LE(t->as_number(), registration) << part;
  }
  EXPECT_NE(report.Path({"segmentation", "noise_points"}), nullptr);
  // The region file is a closed mesh with the reported volume.
  auto shell = io::ReadMesh(out + "/region-0.stl");
  ASSERT_TRUE(shell.ok());
  EXPECT_EQ(shell->mesh.faces.size(), regions[0].Find("triangles")->as_number());
  auto all = io::ReadMesh(out + "/delta.stl");
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->mesh.faces.size(), shell->mesh.faces.size());
}

TEST(RunCli, NoDamageIsSuccessWithAnEmptyDeltaAndConfigOverrides) {
  const std::string dir = testing::TempPath("case-clean");
  auto r = Deltavol(
      "synth --part cylinder --size-mm 24 --max-edge-mm 0.6 --spacing-mm 0.3 "
      "--dents 0 --out " +
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string config = dir + "/settings.json";
  ASSERT_TRUE(io::WriteFileAtomic(config, R"({"offset": {"max_iterations": 5}})").ok());
  r = Deltavol("run --json --config " + config + " --mesh " + dir + "/ref.stl --scan " + dir +
               "/scan.ply --out " + dir + "/result");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("\"total_volume_mm3\": 0"));
  EXPECT_THAT(r.out, HasSubstr("\"max_iterations\": 5"));
  auto delta = io::ReadFile(dir + "/result/delta.stl", 1 << 20);
  ASSERT_TRUE(delta.ok());
  EXPECT_EQ(delta->view().size(), 84u);  // a valid binary STL with zero triangles
}

// Each settings flag reaches the settings the run used (report.json's "settings"), over the
// config file's value.
TEST(RunCli, SettingsFlagsOverrideTheConfigFile) {
  const std::string dir = testing::TempPath("settings-flags");
  auto r = Deltavol(
      "synth --part cylinder --size-mm 20 --max-edge-mm 0.8 --spacing-mm 0.35 "
      "--dents 1 --dent-radius-mm 3 --dent-depth-mm 0.6 --stations 4 --out " +
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string config = dir + "/settings.json";
  ASSERT_TRUE(
      io::WriteFileAtomic(config, R"({"construction": {"mode": "scan"}, "threads": 3})").ok());
  r = Deltavol("run --json --config " + config + " --mesh " + dir + "/ref.stl --scan " + dir +
               "/scan.ply --out " + dir +
               "/out --construction offset --offset paper "
               "--registration paper_icp --output-frame scan --threads 2 --threshold-mm 0.2 "
               "--density-g-cm3 7.9 --outputs stl,ply");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto report = ParseJson(r.stdout_text);
  ASSERT_TRUE(report.ok()) << r.out;
  EXPECT_EQ(report->Path({"settings", "construction", "mode"})->as_string(), "offset");
  EXPECT_EQ(report->Path({"settings", "offset", "method"})->as_string(), "paper");
  EXPECT_EQ(report->Path({"settings", "registration", "method"})->as_string(), "paper_icp");
  EXPECT_EQ(report->Path({"settings", "output_frame"})->as_string(), "scan");
  EXPECT_EQ(report->Path({"settings", "threads"})->as_number(), 2);
  EXPECT_EQ(report->Path({"settings", "damage", "threshold_mm"})->as_number(), 0.2);
  EXPECT_EQ(report->Path({"settings", "report", "density_g_cm3"})->as_number(), 7.9);
  EXPECT_TRUE(report->Path({"settings", "outputs", "deviation_ply"})->as_bool());
}

// A typo or a bad value in a settings file gets the same message from `run` and `submit`, and
// `submit` says so before it connects or uploads anything (no server listens here).
TEST(RunCli, RunAndSubmitReadASettingsFileWithTheSameWords) {
  const std::string dir = testing::TempPath("config-typo");
  std::filesystem::create_directories(dir);
  const std::string mesh = dir + "/ref.stl", scan = dir + "/scan.xyz";
  ASSERT_TRUE(io::WriteStlBinary(mesh, testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1))).ok());
  ASSERT_TRUE(io::WriteFileAtomic(scan, "0 0 0\n1 0 0\n0 1 0\n").ok());
  for (const auto& [text, words] : std::vector<std::pair<std::string, std::string>>{
           {R"({"damage": {"treshold_mm": 1}})", "settings: damage.treshold_mm: unknown setting"},
           {R"({"scan": {"voxel_factor": 50}})",
            "settings: scan.voxel_factor must be in [0.1, 10]"},
           {R"({"offset": {"method": "fast"}})",
            "offset.method: must be least_squares or paper"}}) {
    const std::string config = dir + "/settings.json";
    ASSERT_TRUE(io::WriteFileAtomic(config, text).ok());
    const auto run = Deltavol("run --config " + config + " --mesh " + mesh + " --scan " + scan +
                              " --out " + dir + "/out");
    EXPECT_EQ(run.exit_code, 2) << run.out;
    EXPECT_THAT(run.out, HasSubstr(words));
    const auto submit = Deltavol("submit --server 127.0.0.1:1 --config " + config + " --mesh " +
                                 mesh + " --scan " + scan);
    EXPECT_EQ(submit.exit_code, 2) << submit.out;
    EXPECT_THAT(submit.out, HasSubstr(words));
  }
  const auto flag =
      Deltavol("submit --server 127.0.0.1:1 --threads 5000 --mesh " + mesh + " --scan " + scan);
  EXPECT_EQ(flag.exit_code, 2) << flag.out;
  EXPECT_THAT(flag.out, HasSubstr("settings: threads must be in [0, 1024]"));
}

// A real part from a file (--part mesh): scaled to --size-mm, its truth from the mesh; an open
// mesh, a missing --mesh and --mesh with another part are refused with exit 2.
TEST(RunCli, SynthDamagesAMeshFromAFile) {
  const std::string closed = testing::TempPath("part-box.stl");
  ASSERT_TRUE(io::WriteStlBinary(closed, testing::Box(Vec3(0, 0, 0), Vec3(10, 8, 6))).ok());
  const std::string dir = testing::TempPath("case-mesh");
  auto r = Deltavol("synth --part mesh --mesh " + closed +
                    " --size-mm 30 --dent-radius-mm 3 "
                    "--dent-depth-mm 1 --spacing-mm 0.5 --stations 3 --seed 2 --out " +
                    dir);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const JsonValue gt = ReadJson(dir + "/gt.json");
  EXPECT_EQ(gt.Find("part")->as_string(), "mesh");
  EXPECT_NEAR(gt.Find("ref_volume_mm3")->as_number(), 30 * 24 * 18, 1e-3);
  EXPECT_GT(gt.Find("delta_volume_vs_ref_mm3")->as_number(), 0);
  EXPECT_EQ(gt.Find("regions")->as_number(), 1);
  TriangleMesh open = testing::Box(Vec3(0, 0, 0), Vec3(10, 8, 6));
  open.faces.pop_back();
  const std::string open_path = testing::TempPath("part-open.stl");
  ASSERT_TRUE(io::WriteStlBinary(open_path, open).ok());
  r = Deltavol("synth --part mesh --mesh " + open_path + " --out " + testing::TempPath("o1"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("not closed"));
  r = Deltavol("synth --part mesh --out " + testing::TempPath("o2"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--part mesh needs --mesh FILE"));
  r = Deltavol("synth --part box --mesh " + closed + " --out " + testing::TempPath("o3"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("only for --part mesh"));
  r = Deltavol("synth --part fillet --fillet-mm 3 --spacing-mm 0.5 --stations 3 --out " +
               testing::TempPath("o4"));
  EXPECT_EQ(r.exit_code, 0) << r.out;
}

TEST(RunCli, BadArgumentsAndInputsExitWithTwo) {
  const std::string mesh = testing::TempPath("run-box.stl");
  ASSERT_TRUE(io::WriteStlBinary(mesh, testing::Box(Vec3(0, 0, 0), Vec3(10, 10, 10))).ok());
  auto r = Deltavol("run --mesh " + mesh + " --scan " + testing::TempPath("none.ply") + " --out " +
                    testing::TempPath("o"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("no such file"));
  r = Deltavol("run --mesh " + mesh);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--out is required"));
  const std::string bad_config = testing::TempPath("bad.json");
  ASSERT_TRUE(io::WriteFileAtomic(bad_config, R"({"damage": {"threshold": 1}})").ok());
  r = Deltavol("run --config " + bad_config + " --mesh " + mesh + " --scan x.ply --out o");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("damage.threshold: unknown setting"));
  r = Deltavol("run --initial-transform 1,2,3 --mesh " + mesh + " --scan x.ply --out o");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("16 numbers"));
  r = Deltavol("synth --part teapot --out " + testing::TempPath("t"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unknown part"));
  r = Deltavol("run --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr("Exit codes"));
  // A pipeline error names the inputs (a reference with a hole: not a closed solid).
  TriangleMesh open_box = testing::Box(Vec3(0, 0, 0), Vec3(10, 10, 10));
  open_box.faces.pop_back();
  const std::string open_mesh = testing::TempPath("run-open-box.stl");
  ASSERT_TRUE(io::WriteStlBinary(open_mesh, open_box).ok());
  const std::string scan = testing::TempPath("run-box-scan.xyz");
  std::string xyz;
  for (double x = 0.5; x < 10; x += 1) xyz += std::to_string(x) + " 5 10\n";
  ASSERT_TRUE(io::WriteFileAtomic(scan, xyz).ok());
  r = Deltavol("run --mesh " + open_mesh + " --scan " + scan + " --out " + testing::TempPath("o2"));
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_THAT(r.out, HasSubstr("not a closed solid"));
  EXPECT_THAT(r.out, HasSubstr("(mesh " + open_mesh + ", scan " + scan + ")"));
  r = Deltavol("run --outputs stl,pdf --mesh " + mesh + " --scan x.ply --out o");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--outputs: unknown output 'pdf'"));
  r = Deltavol("run --outputs stl,,ply --mesh " + mesh + " --scan x.ply --out o");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unknown output ''"));
  for (const char* density : {"0", "-7.9", "abc", "31"}) {
    r = Deltavol(std::string("run --density-g-cm3 ") + density + " --mesh " + mesh +
                 " --scan x.ply --out o");
    EXPECT_EQ(r.exit_code, 2) << density;
    EXPECT_THAT(r.out, HasSubstr("--density-g-cm3 must be a density in (0, 30]")) << density;
  }
}

// --outputs stl,3mf,ply: delta.3mf and deviation.ply beside the STLs, listed in report.json with
// the deviation's classes (the files' content: outputs_test; an independent PLY reader:
// deviation_open3d_test.py). An output folder that cannot be written is named.
TEST(RunCli, OutputsAddThreeMfAndTheDeviationMap) {
  const std::string dir = testing::TempPath("case-outputs");
  auto r = Deltavol(
      "synth --part cylinder --size-mm 30 --max-edge-mm 0.8 --spacing-mm 0.3 "
      "--seed 5 --out " +
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string out = dir + "/result";
  r = Deltavol("run --outputs stl,3mf,ply --mesh " + dir + "/ref.stl --scan " + dir +
               "/scan.ply --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  for (const char* f : {"delta.stl", "delta.3mf", "deviation.ply", "report.json"}) {
    EXPECT_TRUE(std::filesystem::is_regular_file(out + "/" + f)) << f;
  }
  const JsonValue report = ReadJson(out + "/report.json");
  std::vector<std::string> listed;
  for (const auto& f : report.Find("outputs")->items()) listed.push_back(f.as_string());
  EXPECT_THAT(listed, ::testing::Contains("delta.3mf"));
  EXPECT_THAT(listed, ::testing::Contains("deviation.ply"));
  EXPECT_EQ(listed.back(), "report.json");
  const double points = report.Path({"deviation", "points"})->as_number();
  double classes = 0;
  for (const auto& [k, v] : report.Path({"deviation", "classes"})->members()) {
    classes += v.as_number();
  }
  EXPECT_EQ(classes, points);
  EXPECT_GT(report.Path({"deviation", "classes", "damaged"})->as_number(), 0);
  EXPECT_TRUE(report.Path({"settings", "outputs", "deviation_ply"})->as_bool());
  // The uncertainty always; the mass with a density (Ti-6Al-4V here).
  const JsonValue* u = report.Path({"total_volume_uncertainty_mm3", "total"});
  ASSERT_NE(u, nullptr);
  EXPECT_GT(u->as_number(), 0);
  EXPECT_EQ(report.Find("total_mass_g"), nullptr);
  r = Deltavol("run --density-g-cm3 4.43 --mesh " + dir + "/ref.stl --scan " + dir +
               "/scan.ply --out " + out + "-mass");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const JsonValue massed = ReadJson(out + "-mass/report.json");
  EXPECT_NEAR(massed.Find("total_mass_g")->as_number(),
              massed.Find("total_volume_mm3")->as_number() * 4.43e-3, 1e-9);
  EXPECT_NEAR(massed.Find("regions")->items()[0].Find("mass_g")->as_number(),
              massed.Find("regions")->items()[0].Find("volume_mm3")->as_number() * 4.43e-3, 1e-9);
  // A file where the output folder should be.
  const std::string blocked = testing::TempPath("outputs-blocked");
  ASSERT_TRUE(io::WriteFileAtomic(blocked, "x").ok());
  r = Deltavol("run --outputs 3mf --mesh " + dir + "/ref.stl --scan " + dir + "/scan.ply --out " +
               blocked + "/sub");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr(blocked));
}

}  // namespace
}  // namespace deltavol
