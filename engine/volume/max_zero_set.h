// The zero set of g = max(a, b) for two scalar fields sampled on a regular grid (marching
// tetrahedra): the boundary of the intersection {a < 0} and {b < 0}, e.g. inside the CAD and
// outside the scanned part (volume/scan_shell.h).
//
// Each cube is split into the six Freudenthal/Kuhn tetrahedra around its main diagonal, so
// neighbouring cubes agree on every face and the surface is closed. The topology follows the
// signs of g at the nodes (a node with g >= 0 is outside). Each edge whose ends differ in sign
// gets one vertex, where the first of the two fields (each linear along the edge) crosses zero,
// so the vertex lies on the true surface; where a tetrahedron's surface goes over from a's zero
// set to b's, a vertex on the crease (a = b = 0 on the tetrahedron's face, computed from that
// face alone, so both tetrahedra sharing it agree) splits it into a flat part on each side:
// interpolating g itself would cut every edge where the two surfaces meet (a dent's rim).
//
// Grid: node (x, y, z) at origin + h (x, y, z), x fastest; fields #nodes. component[i] >= 0 for
// the nodes with g < 0 whose surface is wanted (a connected component id < components), -1 else.
// Deterministic for any thread count.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"

namespace deltavol::volume {

struct NodeGrid {
  Vec3 origin = Vec3::Zero();
  double h = 1;
  int n[3] = {0, 0, 0};
  int64_t size() const { return int64_t{n[0]} * n[1] * n[2]; }
  int64_t Index(int x, int y, int z) const { return (int64_t{z} * n[1] + y) * n[0] + x; }
  Vec3 Node(int x, int y, int z) const { return origin + h * Vec3(x, y, z); }
  Vec3 Node(int64_t i) const {
    return Node(static_cast<int>(i % n[0]), static_cast<int>((i / n[0]) % n[1]),
                static_cast<int>(i / (int64_t{n[0]} * n[1])));
  }
};

// The seven positive offsets of the Freudenthal/Kuhn triangulation: every tetrahedron edge joins
// a node v to v + e, e in {0,1}^3 \ {0}.
inline constexpr int kKuhnEdges[7][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0},
                                         {1, 0, 1}, {0, 1, 1}, {1, 1, 1}};

struct ZeroSetShell {
  TriangleMesh mesh;               // closed, outward (towards g > 0), mesh frame
  std::vector<uint8_t> face_on_a;  // #F: the face lies on a's zero set (else on b's)
};

// One shell per component id, in id order.
std::vector<ZeroSetShell> ExtractMaxZeroSet(const NodeGrid& grid, std::span<const float> a,
                                            std::span<const float> b,
                                            std::span<const int32_t> component, int components);

}  // namespace deltavol::volume
