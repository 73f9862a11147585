// The box a region's scan-construction grid must cover (volume/scan_shell.h). The delta lies
// inside the CAD solid and outside the scanned one: it is bounded by the CAD surface over the
// damage and by the scanned surface below it, so a grid around both (plus the scan field's
// reach) holds it, and is much smaller than the damage grown by the same margin on every side
// (along the CAD normal the damage is only as thick as it is deep). All in the mesh frame, mm.
#pragma once

#include <span>

#include "common/geometry.h"

namespace deltavol::volume {

// Bounds of the part of the mesh's surface inside `box`: every triangle clipped to the box
// (Sutherland-Hodgman against its six planes). Empty when no triangle meets the box.
Aabb ClippedSurfaceBounds(const TriangleMesh& mesh, const Aabb& box);

// The box of the delta of a region whose scan lies below the CAD at `below` (the damaged points
// and the scan points deeper than the noise, mesh frame):
//   A = box(below) grown by `tangential` (how far past a point the fitted scan surface can
//       leave the CAD: the fit's kernel and a few grid steps),
//   result = A meeting (the box of `below` and of the CAD surface inside A, grown by `normal`:
//       the scan field's band and a few steps),
// both within `limit`. Empty when `below` is empty.
Aabb DeltaBounds(const TriangleMesh& cad, std::span<const Vec3> below, const Aabb& limit,
                 double tangential, double normal);

}  // namespace deltavol::volume
