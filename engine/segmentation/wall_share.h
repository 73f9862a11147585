// Steep walls in a region's damaged points, from the scan alone (before any offset fit): the
// share of the points that lie on walls steeper than `wall_deg` from the CAD surface under them.
//
// The offset constructions (Algorithm 1, the least-squares fit) build a height field over the CAD
// segment. Over a cube of side c the projections of a height field whose slope stays below
// theta span depths of at most sqrt(3) c tan(theta); the points binned by their projection into
// cubes of side `cell_mm` whose depths span more than that (plus 6 sigma of noise) lie on a
// steeper wall, or on a surface that folds over the CAD (a machined pocket's walls, a notch, an
// undercut). The points of such cells, over all points, is the share.
//
// Shapes: projections #P (closest points on the CAD, mesh frame, mm), depths #P (mm, > 0 below
// the CAD surface; the damaged points only). Deterministic, single pass, O(P log P).
#pragma once

#include <span>

#include "common/geometry.h"

namespace deltavol::segmentation {

// 0 for fewer than 2 points or a non-positive cell.
double SteepPointShare(std::span<const Vec3> projections, std::span<const double> depths,
                       double cell_mm, double wall_deg, double sigma_mm);

}  // namespace deltavol::segmentation
