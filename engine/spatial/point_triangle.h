// Closest point on a triangle (Ericson, Real-Time Collision Detection, 5.1.5), i.e. the minimiser
// of the paper's Eqs. (2)-(3): Q(s,t) = |T(s,t) - P|^2 with T = B + s E0 + t E1, s,t >= 0, s+t
// <= 1. Robust to degenerate (zero-area, collapsed) triangles, which fall back to their edges.
#pragma once

#include <cstdint>

#include "common/geometry.h"

namespace deltavol::spatial {

// Which feature of the triangle the closest point lies on. Edges are numbered by their first
// corner: edge 0 = (a,b), 1 = (b,c), 2 = (c,a), matching MeshTopology::face_edges.
enum class Feature : uint8_t { kNone = 0, kFace, kEdge, kVertex };

struct TrianglePoint {
  Vec3 point;
  Vec3 bary;  // weights of a, b, c (sum to 1)
  double squared_distance;
  Feature feature;
  uint8_t local_index;  // vertex 0..2 or edge 0..2; 0 for kFace
};

TrianglePoint ClosestPointOnTriangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c);

}  // namespace deltavol::spatial
