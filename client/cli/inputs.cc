#include "cli/inputs.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "cli/commands.h"
#include "io/file_buffer.h"

namespace deltavol::cli {

std::set<std::string> Union(std::set<std::string> a, const std::set<std::string>& b) {
  a.insert(b.begin(), b.end());
  return a;
}

StatusOr<pipeline::PipelineSettings::Outputs> ParseOutputs(const std::string& text) {
  pipeline::PipelineSettings::Outputs out;
  size_t start = 0;
  for (;;) {
    const size_t comma = text.find(',', start);
    const std::string name = text.substr(start, comma == std::string::npos ? comma : comma - start);
    if (name == "3mf") {
      out.threemf = true;
    } else if (name == "ply") {
      out.deviation_ply = true;
    } else if (name == "html") {
      out.html = true;
    } else if (name != "stl" && name != "json") {
      return InvalidArgumentError("--outputs: unknown output '" + name +
                                  "' (known: stl, json, 3mf, ply, html)");
    }
    if (comma == std::string::npos) return out;
    start = comma + 1;
  }
}

StatusOr<double> ParseDensity(const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !(v > 0 && v <= 30)) {
    return InvalidArgumentError("--density-g-cm3 must be a density in (0, 30] g/cm^3, not '" +
                                text + "'");
  }
  return v;
}

StatusOr<std::vector<double>> ParseNumberList(const std::string& text, const char* flag) {
  std::vector<double> v;
  size_t start = 0;
  while (start <= text.size()) {
    const size_t comma = std::min(text.find(',', start), text.size());
    const std::string tok = text.substr(start, comma - start);
    char* end = nullptr;
    const double d = std::strtod(tok.c_str(), &end);
    if (tok.empty() || end != tok.c_str() + tok.size() || !std::isfinite(d)) {
      return InvalidArgumentError(std::string("--") + flag + ": '" + tok + "' is not a number");
    }
    v.push_back(d);
    start = comma + 1;
  }
  return v;
}

int ExitCodeOf(const Status& st) {
  switch (st.code()) {
    case StatusCode::kInvalidArgument:
    case StatusCode::kNotFound:
    case StatusCode::kOutOfRange:
      return kExitBadInput;
    case StatusCode::kFailedPrecondition:
      return kExitMismatch;
    case StatusCode::kCancelled:
      return kExitCancelled;
    case StatusCode::kUnavailable:
    case StatusCode::kDeadlineExceeded:
      return kExitUnavailable;
    case StatusCode::kUnauthenticated:
    case StatusCode::kPermissionDenied:
      return kExitDenied;
    default:
      return kExitFailure;
  }
}

int Fail(const char* command, const Status& st) {
  std::fprintf(stderr, "deltavol %s: %s\n", command, st.message().c_str());
  return ExitCodeOf(st);
}

StatusOr<io::ReadSettings> ReadSettingsFromArgs(const Args& args) {
  io::ReadSettings rs;
  DELTAVOL_ASSIGN_OR_RETURN(rs.max_file_bytes, args.GetUint("max-file-bytes", rs.max_file_bytes));
  DELTAVOL_ASSIGN_OR_RETURN(rs.max_points, args.GetUint("max-points", rs.max_points));
  DELTAVOL_ASSIGN_OR_RETURN(rs.max_triangles, args.GetUint("max-triangles", rs.max_triangles));
  rs.skip_invalid_points = args.Has("skip-invalid-points");
  return rs;
}

namespace {

// --mesh and --mesh-format.
StatusOr<std::pair<std::string, io::MeshFormat>> MeshPathAndFormat(const Args& args) {
  const auto path = args.Get("mesh");
  if (!path) return InvalidArgumentError("--mesh is required (see --help)");
  io::MeshFormat format = io::MeshFormat::kAuto;
  if (auto f = args.Get("mesh-format")) {
    DELTAVOL_ASSIGN_OR_RETURN(format, io::MeshFormatFromName(*f));
  }
  return std::pair{*path, format};
}

}  // namespace

StatusOr<LoadedMesh> LoadMesh(const Args& args, const io::ReadSettings& rs) {
  LoadedMesh m;
  DELTAVOL_ASSIGN_OR_RETURN(auto input, MeshPathAndFormat(args));
  m.path = input.first;
  DELTAVOL_ASSIGN_OR_RETURN(m.read, io::ReadMesh(m.path, rs, input.second));
  mesh::WeldSettings ws;
  DELTAVOL_ASSIGN_OR_RETURN(ws.relative_tolerance,
                            args.GetDouble("weld-tolerance", ws.relative_tolerance));
  DELTAVOL_ASSIGN_OR_RETURN(m.weld, mesh::WeldMesh(m.read.mesh, ws));
  if (m.weld.mesh.faces.empty()) {
    return InvalidArgumentError(m.path + ": no valid triangles after welding");
  }
  return m;
}

StatusOr<std::shared_ptr<const pipeline::PreparedMesh>> PrepareMeshFromArgs(
    const Args& args, const io::ReadSettings& rs, const mesh::WeldSettings& weld) {
  DELTAVOL_ASSIGN_OR_RETURN(auto input, MeshPathAndFormat(args));
  DELTAVOL_ASSIGN_OR_RETURN(io::FileContents data, io::ReadFile(input.first, rs.max_file_bytes));
  return pipeline::PrepareMesh(data.view(), input.first, input.second, rs, weld);
}

StatusOr<pipeline::PreparedScan> PrepareScanFromArgs(const Args& args, const io::ReadSettings& rs) {
  const auto path = args.Get("scan");
  if (!path) return InvalidArgumentError("--scan is required (see --help)");
  io::CloudFormat format = io::CloudFormat::kAuto;
  if (auto f = args.Get("scan-format")) {
    DELTAVOL_ASSIGN_OR_RETURN(format, io::CloudFormatFromName(*f));
  }
  DELTAVOL_ASSIGN_OR_RETURN(io::FileContents data, io::ReadFile(*path, rs.max_file_bytes));
  return pipeline::PrepareScan(data.view(), *path, format, rs);
}

}  // namespace deltavol::cli
