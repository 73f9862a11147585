// `deltavol run`: the delta-volume pipeline on local files.
#include <spdlog/spdlog.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/inputs.h"
#include "cli/settings_flags.h"
#include "io/file_buffer.h"
#include "pipeline/pipeline.h"
#include "pipeline/repair.h"
#include "pipeline/settings_json.h"

namespace deltavol::cli {
namespace {

constexpr const char* kHelp = R"(Usage: deltavol run --mesh REF --scan SCAN --out DIR [options]

Computes the delta volume of a damaged part: the material to add to the scanned part to restore
the reference (CAD) mesh. Pipeline (the paper's Fig. 3): radius outlier removal, ICP registration
of the scan to the mesh, damaged points (deeper than the threshold below the CAD surface), the
mesh segments under them, iterative node offset with fixed boundary (Algorithm 1), closed shells
with boundary flattening.

Writes, in the mesh (CAD) frame unless --output-frame scan, mm:
  DIR/delta.stl        all regions' closed shells (zero triangles when no damage is found)
  DIR/region-<k>.stl   one closed shell per region
  DIR/excess-<k>.stl   material above the CAD surface (to machine off), never in delta.stl
  DIR/report.json      inputs, settings, registration, regions, timings (docs/report.md)
  with --outputs 3mf:  DIR/delta.3mf   every region one object (excess regions as non-build
                       objects), millimetres, region values in the metadata (lib3mf)
  with --outputs ply:  DIR/deviation.ply   every scan point with its signed distance to the
                       CAD, region and class, coloured blue (below) - grey - red (above)
  with --outputs html: DIR/report.html     one self-contained printable page: summary, regions,
                       deviation histogram, registration quality, warnings

Options:
  --mesh FILE              reference mesh: STL, OBJ, PLY (required)
  --scan FILE              scan: PLY, PCD, XYZ/ASC/CSV/PTS/TXT (required)
  --out DIR                output directory, created if missing (required)
  --threshold-mm X         fixed damage threshold below the CAD surface (high; low = X/2);
                           default: automatic, 6 / 3 x the scan noise estimated from the data
  --config FILE            settings JSON (docs/settings.md; `deltavol settings` prints the
                           defaults); flags override it
  --no-register            the scan is already in the mesh frame: skip registration
  --initial-transform M    first guess of T_mesh_scan: 16 numbers, row-major, comma-separated;
                           skips the global search (with --no-register: used as is)
  --registration M         robust (default: global alignment + robust point-to-plane) or
                           paper_icp (the paper's point-to-point ICP from the given pose)
  --offset M               least_squares (default: node offsets fitted to the points with a
                           smoothness term) or paper (Algorithm 1, iterative mean offset)
  --construction C         auto (default): each region from its offset fit, or from its scan
                           points where the offset cannot represent it (walls, notches, chips
                           around edges); offset: always the offset fit (the paper's method);
                           scan: always the scan (report.json says which and why)
  --output-frame F         mesh (default): outputs in the CAD frame; scan: in the scan's frame
                           (the DED cell's, where the part is fixtured)
  --outputs LIST           files beyond the default stl,json: 3mf, ply, html (e.g. stl,3mf,html)
  --density-g-cm3 X        the deposit's density: report.json gives the delta's mass (g)
  --threads N              worker threads (default: all cores)
  --json                   also print report.json on stdout
  --mesh-format FMT, --scan-format FMT, --weld-tolerance R, --skip-invalid-points,
  --max-file-bytes N, --max-points N, --max-triangles N   as for 'deltavol inspect'

Exit codes:
  0  success (also when no damage is found)
  1  internal error
  2  bad arguments or bad input (the message names the file and the problem)
  3  the scan does not match the part (registration found too few inliers)
  4  cancelled (SIGINT / SIGTERM)
)";

CancelToken g_cancel;

void OnSignal(int) { g_cancel.Cancel(); }

// "r00,r01,...,r33": a rigid 4x4 transform, row-major.
StatusOr<registration::Transform> ParseMatrix4(const std::string& text) {
  DELTAVOL_ASSIGN_OR_RETURN(std::vector<double> v, ParseNumberList(text, "initial-transform"));
  if (v.size() != 16) {
    return InvalidArgumentError("--initial-transform needs 16 numbers, got " +
                                std::to_string(v.size()));
  }
  registration::Transform T;
  for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = v[i];
  if (Status st = registration::ValidateRigid(T); !st.ok()) {
    return InvalidArgumentError("--initial-transform is " + st.message());
  }
  return T;
}

}  // namespace

int RunRun(const std::vector<std::string>& argv) {
  auto args = Args::Parse(
      argv, Union(Union(kInputValueFlags, kSettingsValueFlags), {"out", "initial-transform"}),
      Union(Union(kInputBoolFlags, kSettingsBoolFlags), {"json", "help"}));
  if (!args.ok()) return Fail("run", args.status());
  if (args->Has("help")) {
    std::fputs(kHelp, stdout);
    return kExitOk;
  }
  const auto out_dir = args->Get("out");
  if (!out_dir) return Fail("run", InvalidArgumentError("--out is required (see --help)"));

  auto parsed = SettingsFromFlags(*args);
  if (!parsed.ok()) return Fail("run", parsed.status());
  const pipeline::PipelineSettings& settings = *parsed;
  std::optional<registration::Transform> initial;
  if (auto text = args->Get("initial-transform")) {
    auto parsed = ParseMatrix4(*text);
    if (!parsed.ok()) return Fail("run", parsed.status());
    initial = *parsed;
  }
  auto rs = ReadSettingsFromArgs(*args);
  if (!rs.ok()) return Fail("run", rs.status());
  auto mesh = PrepareMeshFromArgs(*args, *rs, settings.weld);
  if (!mesh.ok()) return Fail("run", mesh.status());
  auto scan = PrepareScanFromArgs(*args, *rs);
  if (!scan.ok()) return Fail("run", scan.status());

  std::error_code ec;
  std::filesystem::create_directories(*out_dir, ec);
  if (ec) return Fail("run", InvalidArgumentError(*out_dir + ": cannot create: " + ec.message()));

  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  auto logger = spdlog::get("cli");
  auto progress = [&](std::string_view stage, double f) {
    if (logger) logger->info("{:>3.0f}% {}", 100 * f, stage);
  };
  auto job = pipeline::RunRepair(**mesh, *scan, settings, initial, progress, &g_cancel);
  if (!job.ok()) {  // the pipeline knows no file names: say which inputs it was given
    return Fail("run", Status(job.status().code(), std::string(job.status().message()) + " (mesh " +
                                                       args->Get("mesh").value_or("?") + ", scan " +
                                                       args->Get("scan").value_or("?") + ")"));
  }
  const pipeline::PipelineResult* result = &job->result;
  const std::filesystem::path dir(*out_dir);
  for (const auto& file : job->files) {
    const Status st = io::WriteFileAtomic((dir / file.name).string(), file.bytes);
    if (!st.ok()) return Fail("run", st);
  }
  const std::string& report = job->report_json;
  const Status st = io::WriteFileAtomic((dir / "report.json").string(), report);
  if (!st.ok()) return Fail("run", st);
  if (logger) {
    logger->info(
        "{} region(s), total delta volume {:.4f} mm^3; {} excess region(s), {:.4f} mm^3; "
        "wrote {}",
        result->regions.size(), result->total_volume_mm3, result->excess_regions.size(),
        result->total_excess_volume_mm3, dir.string());
    for (const auto& w : result->warnings) logger->warn("{}", w);
  }
  if (args->Has("json")) std::fputs(report.c_str(), stdout);
  return kExitOk;
}

}  // namespace deltavol::cli
