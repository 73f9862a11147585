// 3MF output through lib3mf (Debian lib3mf-dev 1.8, its C interface; no lib3mf type in
// this header): the delta volume as a 3MF package that slicers and DED planning tools open.
#pragma once

#include <span>
#include <string>
#include <utility>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::io {

struct ThreeMfObject {
  std::string name;          // e.g. "region-0"
  const TriangleMesh* mesh;  // closed, outward-oriented, mm
  bool build = true;         // an item of the build (material to print); false: a resource of
                             // type "other", kept in the file but not built (excess material)
};

// The package's bytes, the same for the same input (fixed object UUIDs and ZIP entry times):
// units millimetre, one mesh object per entry, the build items, and model
// metadata (names of the 3MF core specification only: Title, Designer, Description, Copyright,
// LicenseTerms, Rating, CreationDate, ModificationDate, Application; lib3mf 1.8 cannot declare a
// namespace for others). INVALID_ARGUMENT for another metadata name, an empty mesh or more than
// 2^31 vertices; INTERNAL with lib3mf's error code when it fails.
StatusOr<std::string> EncodeThreeMf(std::span<const ThreeMfObject> objects,
                                    std::span<const std::pair<std::string, std::string>> metadata);

}  // namespace deltavol::io
