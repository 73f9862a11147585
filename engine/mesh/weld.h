// Welding a triangle soup (e.g. from STL) into an indexed mesh, and basic cleaning.
//
// Vertices closer than `tolerance = relative_tolerance * bbox diagonal` are merged into the one
// that occurs first in the input (deterministic, independent of thread count). Afterwards:
//   - faces with a repeated vertex index (degenerate, often created by the merge) are removed;
//   - duplicate faces (same three vertices in any order) are removed, keeping the first;
//   - vertices no face references are dropped.
// Faces with three distinct but collinear vertices (zero area) are kept, because removing them
// would open the surface, and are counted in `zero_area_faces`.
#pragma once

#include <cstdint>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::mesh {

struct WeldSettings {
  // Merge distance as a fraction of the bounding-box diagonal. 1e-6 is ~0.1 um on a 100 mm
  // part: far below any CAD feature, above float32 rounding of STL coordinates. 0 merges only
  // bit-identical positions.
  double relative_tolerance = 1e-6;
};

struct WeldResult {
  TriangleMesh mesh;
  double tolerance_mm = 0;  // absolute merge distance used
  uint64_t input_vertices = 0;
  uint64_t input_faces = 0;
  uint64_t merged_vertices = 0;        // input vertices merged into another one
  uint64_t unreferenced_vertices = 0;  // vertices dropped because no face used them
  uint64_t degenerate_faces_removed = 0;
  uint64_t duplicate_faces_removed = 0;
  uint64_t zero_area_faces = 0;  // kept; see above
  // For each output vertex, an input vertex it came from (the first occurrence).
  std::vector<int32_t> source_vertex;
};

// INVALID_ARGUMENT for a negative/NaN tolerance or face indices out of range.
StatusOr<WeldResult> WeldMesh(const TriangleMesh& input, const WeldSettings& settings = {});

}  // namespace deltavol::mesh
