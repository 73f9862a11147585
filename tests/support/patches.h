// Small CAD segments and point sets with analytic answers, for the offset and volume tests.
#pragma once

#include <vector>

#include "common/geometry.h"
#include "mesh/submesh.h"

namespace deltavol::testing {

// (n+1) x (n+1) nodes on z = 0 with spacing h, each quad split along the diagonal that points to
// the centre, so that for n = 2 every triangle contains the centre node. Its own parent ids.
mesh::Submesh FlatPatch(int n, double h);

// n x n points on a regular grid over [0, extent]^2 at z = -depth (cell centres).
std::vector<Vec3> PointsAtDepth(double extent, double depth, int n);

// 20 000 draws over [0, 5]^2 of a dent 0.3 sin(pi x / 5) sin(pi y / 5) deep with 0.02 mm noise;
// with_hole leaves out the points near the centre. Analytic volume 0.3 (10 / pi)^2.
std::vector<Vec3> SineBumpPoints(bool with_hole);

}  // namespace deltavol::testing
