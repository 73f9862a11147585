// Conforming refinement of long edges (for coarse CAD tessellation): every edge longer
// than `max_edge` is split at its midpoint, and each triangle is re-triangulated by the number
// of its split edges (1: two triangles, 2: three, 3: four), so neighbours stay conforming;
// repeated until no edge is longer. Before that, each planar convex quad of two triangles that
// share the longest edge of both (a strip of a CAD tessellation) whose opposite sides take the
// same number of halvings becomes a grid of cells instead (splitting its long diagonal would
// leave slivers: a 52 x 1 mm strip refined to 1.86 mm became 486 faces with edges down to
// 0.03 mm, as a grid 128 faces with edges of 0.95-1.63 mm); the grid's side points are the
// halvings, welded with the neighbours' midpoints. Planar triangles stay in their plane,
// orientation is kept.
#pragma once

#include <span>

#include "common/geometry.h"
#include "common/status.h"
#include "mesh/submesh.h"

namespace deltavol::mesh {

// INVALID_ARGUMENT for max_edge <= 0; RESOURCE_EXHAUSTED if the result would exceed max_faces.
// `keep` (optional): only the faces whose bounding box meets one of these boxes are made; the
// others are dropped as soon as they appear (a strip's grid cells, a split's pieces), and unused
// vertices at the end. Each kept face is exactly the face the whole refinement makes there
// (every split depends on one edge's length, every pattern on one face's own edges), so
// refining around a dent costs what the dent's neighbourhood holds, not the whole CAD face.
StatusOr<TriangleMesh> RefineLongEdges(const TriangleMesh& mesh, double max_edge,
                                       size_t max_faces = 5'000'000,
                                       std::span<const Aabb> keep = {});

double MaxEdgeLength(const TriangleMesh& mesh);

// Splits at its midpoint every interior edge (two faces) whose two nodes are both boundary nodes:
// a fixed-boundary offset moves neither, so the shell would pinch along such an edge (a
// non-manifold edge shared by four faces). The midpoints are appended after the existing
// vertices (whose ids are kept; parent_vertex -1 for the new ones) and become internal nodes;
// the halves of a face keep its parent_face. *splits (optional): edges split.
Submesh SplitPinchEdges(const Submesh& segment, size_t* splits = nullptr);

}  // namespace deltavol::mesh
