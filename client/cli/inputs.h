// Input handling shared by the subcommands: reader limits from flags, mesh + weld, scan.
#pragma once

#include <string>
#include <vector>

#include "cli/args.h"
#include "io/cloud_io.h"
#include "io/mesh_io.h"
#include "mesh/weld.h"
#include "pipeline/repair.h"

namespace deltavol::cli {

// Flags every command that reads files accepts (value flags and boolean flags).
inline const std::set<std::string> kInputValueFlags = {
    "mesh",           "scan",           "mesh-format", "scan-format",
    "weld-tolerance", "max-file-bytes", "max-points",  "max-triangles"};
inline const std::set<std::string> kInputBoolFlags = {"skip-invalid-points"};

struct LoadedMesh {
  std::string path;
  io::MeshReadResult read;
  mesh::WeldResult weld;
};

StatusOr<io::ReadSettings> ReadSettingsFromArgs(const Args& args);
StatusOr<LoadedMesh> LoadMesh(const Args& args, const io::ReadSettings& rs);

// --mesh / --scan read and prepared for pipeline::RunRepair (the daemon's code path).
StatusOr<std::shared_ptr<const pipeline::PreparedMesh>> PrepareMeshFromArgs(
    const Args& args, const io::ReadSettings& rs, const mesh::WeldSettings& weld);
StatusOr<pipeline::PreparedScan> PrepareScanFromArgs(const Args& args, const io::ReadSettings& rs);

// "a,b,c": comma-separated finite numbers (for --initial-transform).
StatusOr<std::vector<double>> ParseNumberList(const std::string& text, const char* flag);

// --outputs: a comma-separated list of stl, json (the minimum, always written), 3mf
// (delta.3mf), ply (deviation.ply) and html (report.html). INVALID_ARGUMENT names an unknown
// entry.
StatusOr<pipeline::PipelineSettings::Outputs> ParseOutputs(const std::string& text);

// --density-g-cm3: a number in (0, 30]; INVALID_ARGUMENT otherwise (0 or below is no density).
StatusOr<double> ParseDensity(const std::string& text);

// The exit code of a status (docs/cli.md).
int ExitCodeOf(const Status& status);
// Prints "deltavol <command>: message" and returns ExitCodeOf(status).
int Fail(const char* command, const Status& status);

// Merges two flag sets.
std::set<std::string> Union(std::set<std::string> a, const std::set<std::string>& b);

}  // namespace deltavol::cli
