#include "io/mesh_io.h"

#include <algorithm>
#include <cctype>

#include "io/file_buffer.h"
#include "io/formats.h"

namespace deltavol::io {
namespace {

using internal::Extension;
using internal::Lower;

MeshFormat Sniff(std::string_view data) {
  if (data.substr(0, 3) == "ply") return MeshFormat::kPly;
  size_t i = 0;
  while (i < data.size() && std::isspace(static_cast<unsigned char>(data[i]))) ++i;
  if (data.substr(i, 5) == "solid" || data.size() >= 84) return MeshFormat::kStl;
  if (data.substr(i, 2) == "v " || data.substr(i, 1) == "#") return MeshFormat::kObj;
  return MeshFormat::kAuto;
}

}  // namespace

StatusOr<MeshFormat> MeshFormatFromName(std::string_view name) {
  const std::string n = Lower(name);
  if (n == "stl") return MeshFormat::kStl;
  if (n == "obj") return MeshFormat::kObj;
  if (n == "ply") return MeshFormat::kPly;
  return InvalidArgumentError("unknown mesh format '" + std::string(name) +
                              "' (expected stl, obj or ply)");
}

StatusOr<MeshReadResult> ParseMesh(std::string_view data, const std::string& name,
                                   const ReadSettings& settings, MeshFormat format) {
  if (format == MeshFormat::kAuto) {
    const std::string ext = Extension(name);
    if (ext == "stl")
      format = MeshFormat::kStl;
    else if (ext == "obj")
      format = MeshFormat::kObj;
    else if (ext == "ply")
      format = MeshFormat::kPly;
    else
      format = Sniff(data);
  }
  if (data.empty()) return InvalidArgumentError(name + ": file is empty");
  switch (format) {
    case MeshFormat::kStl:
      return internal::ParseStl(data, name, settings);
    case MeshFormat::kObj:
      return internal::ParseObj(data, name, settings);
    case MeshFormat::kPly:
      return internal::ParsePlyMesh(data, name, settings);
    case MeshFormat::kAuto:
      break;
  }
  return InvalidArgumentError(name + ": unknown mesh format (expected .stl, .obj or .ply)");
}

StatusOr<MeshReadResult> ReadMesh(const std::string& path, const ReadSettings& settings,
                                  MeshFormat format) {
  DELTAVOL_ASSIGN_OR_RETURN(FileContents data, ReadFile(path, settings.max_file_bytes));
  return ParseMesh(data.view(), path, settings, format);
}

}  // namespace deltavol::io
