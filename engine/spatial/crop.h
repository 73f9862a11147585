// The points of a cloud inside an axis-aligned box (mesh frame, mm), in their order: a parallel
// pass by blocks, the same result for any thread count.
#pragma once

#include <span>
#include <vector>

#include "common/geometry.h"

namespace deltavol::spatial {

// Points p with lo <= p <= hi (each coordinate, inclusive).
std::vector<Vec3> PointsInBox(std::span<const Vec3> points, const Vec3& lo, const Vec3& hi);

}  // namespace deltavol::spatial
