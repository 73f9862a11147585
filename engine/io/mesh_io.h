// Reading triangle meshes: STL (binary and ASCII), OBJ, PLY (ascii, binary LE/BE).
//
// Output is in the file's units (deltavol assumes mm; see `inspect` for a units guess) and frame.
// STL yields a triangle soup (3 vertices per face); weld it with mesh/weld.h. Polygons in OBJ and
// PLY are fan-triangulated. Every failure is INVALID_ARGUMENT (or NOT_FOUND for a missing file)
// with a message naming the file and the line or byte offset of the problem.
#pragma once

#include <string>
#include <string_view>

#include "common/geometry.h"
#include "common/status.h"
#include "io/read_settings.h"

namespace deltavol::io {

enum class MeshFormat { kAuto, kStl, kObj, kPly };

struct MeshReadResult {
  TriangleMesh mesh;
  std::string format;    // "stl-binary", "stl-ascii", "obj", "ply-ascii", "ply-binary-le", ...
  bool is_soup = false;  // true for STL: vertices are not shared between faces
  Warnings warnings;
};

// kAuto picks the format from the extension (.stl .obj .ply), then from the content.
StatusOr<MeshReadResult> ReadMesh(const std::string& path, const ReadSettings& settings = {},
                                  MeshFormat format = MeshFormat::kAuto);

// Same, from bytes already in memory. `name` is used in messages and for extension detection.
StatusOr<MeshReadResult> ParseMesh(std::string_view data, const std::string& name,
                                   const ReadSettings& settings = {},
                                   MeshFormat format = MeshFormat::kAuto);

// "stl", "obj", "ply" (case-insensitive); INVALID_ARGUMENT otherwise.
StatusOr<MeshFormat> MeshFormatFromName(std::string_view name);

}  // namespace deltavol::io
