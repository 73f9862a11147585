// Conforming refinement of long edges (for coarse CAD tessellation, issue 5): every edge longer
// than `max_edge` is split at its midpoint, and each triangle is re-triangulated by the number
// of its split edges (1: two triangles, 2: three, 3: four), so neighbours stay conforming;
// repeated until no edge is longer. Planar triangles stay in their plane, orientation is kept.
#pragma once

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::mesh {

// INVALID_ARGUMENT for max_edge <= 0; RESOURCE_EXHAUSTED if the result would exceed max_faces.
StatusOr<TriangleMesh> RefineLongEdges(const TriangleMesh& mesh, double max_edge,
                                       size_t max_faces = 5'000'000);

double MaxEdgeLength(const TriangleMesh& mesh);

}  // namespace deltavol::mesh
