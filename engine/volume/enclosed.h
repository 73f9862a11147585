// Material the scan construction leaves floating inside a delta volume (volume/scan_shell.h):
// grid nodes outside the delta, g = max(a, b) >= 0 (a = f_cad >= 0: air outside the CAD; b =
// -f_scan >= 0: material of the scanned part), that the grid's faces do not reach. The sign fill
// behind a hole in the scan makes such pieces; a scanned part is one solid and a scanner cannot
// see a void, so they belong to the delta.
#pragma once

#include <cstdint>
#include <span>

#include "volume/max_zero_set.h"

namespace deltavol::volume {

// Reaches the non-delta nodes from the faces of the delta's box (grown by a node: floating
// material lies inside it) over tetrahedron edges (volume/
// max_zero_set.h's Kuhn triangulation). An edge joins two non-delta nodes only where max(a, b)
// of the two linear interpolants stays >= 0 all along it: from an air node to a material node
// it can dip below zero in between (a delta film between them). Every node not reached with
// g >= 0 gets a = b = g = -h. Spans: #nodes each (g = max(a, b) on entry). Returns the number of
// nodes changed.
uint64_t FillEnclosed(const NodeGrid& grid, std::span<float> a, std::span<float> b,
                      std::span<float> g);

}  // namespace deltavol::volume
