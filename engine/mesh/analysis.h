// Whole-mesh properties: connected components, watertightness, signed volume and area.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "common/geometry.h"
#include "mesh/topology.h"

namespace deltavol::mesh {

struct Components {
  std::vector<int32_t> face_label;  // #F, component id in [0, count), numbered by lowest face
  int32_t count = 0;
};

// Faces connected through shared edges (manifold or not) form a component.
Components FaceComponents(const TriangleMesh& mesh, const MeshTopology& topo);

// Every edge shared by exactly two faces that traverse it in opposite directions.
bool IsWatertight(const MeshTopology& topo);
// Two outward shells (components of positive volume) whose solids overlap: points just inside
// one's surface lie inside the other (winding number over 1/2; up to 64 samples per pair of
// shells whose boxes meet, the winding number summed over the other's faces). Returns the pair
// (lower id first; FaceComponents' ids), or {-1, -1}. Shells that only touch, and a void's
// inward shell inside a solid, do not count. Watertight meshes only (`topo` of `mesh`).
std::pair<int32_t, int32_t> OverlappingShells(const TriangleMesh& mesh, const MeshTopology& topo);

// What keeps it from being watertight, for messages: "3 boundary, 0 non-manifold and 0
// inconsistently oriented edges".
std::string WatertightDefects(const MeshTopology& topo);
// The same answer from the mesh alone, without building its topology (a sort of the 3F
// half-edges: every directed edge occurs once and so does its reverse; a face with a repeated
// vertex fails). For output checks of large shells.
bool IsWatertight(const TriangleMesh& mesh);

// Signed volume by the divergence theorem, sum over faces of v0 . (v1 x v2) / 6 (mm^3). Positive
// for a closed mesh with outward (counter-clockwise seen from outside) faces. Deterministic:
// the same bits for any thread count.
double SignedVolume(const TriangleMesh& mesh);

// Total area (mm^2), deterministic as above.
double SurfaceArea(const TriangleMesh& mesh);

}  // namespace deltavol::mesh

namespace deltavol::mesh {

// What `deltavol inspect` and the job reports say about a welded mesh.
struct MeshSummary {
  uint64_t vertices = 0;
  uint64_t faces = 0;
  uint64_t edges = 0;
  Aabb bbox;
  int32_t components = 0;
  uint64_t boundary_edges = 0;
  uint64_t boundary_vertices = 0;
  uint64_t non_manifold_edges = 0;
  uint64_t inconsistent_edges = 0;
  bool watertight = false;
  double signed_volume_mm3 = 0;  // meaningful when watertight
  double area_mm2 = 0;
};

MeshSummary Summarize(const TriangleMesh& mesh, const MeshTopology& topo);

// A guess of the length unit from the bounding-box diagonal, for humans: "mm", "m?", ...
// deltavol always computes in mm; the guess only flags files that are probably not in mm.
struct UnitsGuess {
  std::string unit;    // "mm", "m", "inch or mm", "um"
  std::string reason;  // one sentence
};
UnitsGuess GuessUnits(double bbox_diagonal);

}  // namespace deltavol::mesh
