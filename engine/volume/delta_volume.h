// The closed delta volume of one region (paper Secs. 4.4-4.5): M_segmented (the CAD surface, top)
// and M_offset (the fitted damaged surface, bottom) merged at their shared boundary nodes into
// one consistently oriented shell, with the boundary flattening of Fig. 14; volume, area, depth.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"
#include "mesh/submesh.h"
#include "offset/mesh_offset.h"

namespace deltavol::volume {

struct VolumeSettings {
  // Fig. 14: move each boundary node along the intersection line of the initial and offset
  // planes of its neighbourhood, so the shell's rim follows where the damaged surface leaves the
  // CAD surface instead of the zigzag of element edges. Only without clip_at_surface, which
  // follows the rim inside the elements instead.
  bool flatten_boundary = true;
  // Cut the damaged surface where it crosses the CAD surface (the zero level of the node
  // offsets, linear over each element) and keep only the part below it, so the rim of a dent
  // runs through the elements where it lies. false: every element is kept and nodes fitted
  // above the CAD surface are put back on it (their elements then carry volume the part never
  // lost).
  bool clip_at_surface = true;
  // Ray-cast every shell edge against the shell (CountSelfIntersections).
  bool check_self_intersections = true;
};

struct DeltaVolume {
  TriangleMesh shell;        // closed, outward oriented, mesh frame (mm)
  double volume_mm3 = 0;     // divergence theorem on the shell
  double area_mm2 = 0;       // area of the damaged CAD surface (top of the shell)
  double max_depth_mm = 0;   // largest inward node offset
  double mean_depth_mm = 0;  // volume / area
  Vec3 centroid = Vec3::Zero();
  Aabb bbox;
  bool closed = false;              // every edge shared by two consistently oriented faces
  uint64_t self_intersections = 0;  // edges crossing a non-adjacent face of the shell
  uint64_t flattened_nodes = 0;
  // The output check: closed, consistently oriented, not self-intersecting, positive volume.
  bool valid() const { return closed && self_intersections == 0 && volume_mm3 > 0; }
};

// Edges of `shell` that cross one of its faces not sharing a vertex with the edge, found by
// casting each edge as a segment through the shell's BVH (Embree). Two triangles that intersect
// properly have an edge of one crossing the other, so 0 means no self-intersection (up to
// coplanar overlaps, which a closed, consistently oriented shell cannot have without also
// failing the edge check).
uint64_t CountSelfIntersections(const TriangleMesh& shell);

// Volume centroid of a closed, outward mesh (the box centre when its volume is zero).
Vec3 VolumeCentroid(const TriangleMesh& shell);

DeltaVolume BuildDeltaVolume(const mesh::Submesh& segment, const offset::OffsetResult& offset,
                             const VolumeSettings& settings);

}  // namespace deltavol::volume
