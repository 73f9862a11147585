// Internal to the pipeline: checks of the inputs before any stage runs, each refusing with an
// error that names the problem and what to do about it.
#pragma once

#include <span>

#include "common/geometry.h"
#include "common/status.h"
#include "mesh/topology.h"

namespace deltavol::pipeline {

// INVALID_ARGUMENT unless the reference mesh bounds a solid: the delta is "inside the CAD", and
// the signed distance, the segments' boundaries and the volumes all assume it. A hole, a
// non-manifold fin, faces of mixed orientation or two overlapping shells gave wrong volumes with
// no warning. `topo`: the mesh's topology (mesh::BuildTopology).
Status CheckClosedReference(const TriangleMesh& mesh, const mesh::MeshTopology& topo);

// FAILED_PRECONDITION when the scan is far larger than its part: in other units (a mesh in
// metres with a scan in mm: about 1000 x) or of something else; registration would fail on it
// with no word about units. (A scan far smaller than the part is a partial scan as often as a
// unit error: not refused.) `scan`: non-empty.
Status CheckUnits(const TriangleMesh& mesh, std::span<const Vec3> scan);

}  // namespace deltavol::pipeline
