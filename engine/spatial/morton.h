// Morton (Z-order) sort of points: the spatially coherent order of batch queries and of the
// closest-point index's faces.
//
// Keys are 30-bit Morton codes on a 1024^3 grid over the points' bounding box, packed with the
// point's index as (code << 32 | index) and sorted by a stable LSD radix sort (three 10-bit
// passes, each counted and scattered in parallel over fixed chunks, so the result does not depend
// on the thread count). Ties keep input order. NaN and out-of-range coordinates go to the border
// cells.
#pragma once

#include <cstdint>
#include <span>

#include "common/geometry.h"

namespace deltavol::spatial {

// keys[k] & 0xffffffff is the index of the k-th point along the curve. `keys` and `scratch` hold
// points.size() entries each (no allocation beyond small histograms). points.size() < 2^32.
void MortonSort(std::span<const Vec3> points, std::span<uint64_t> keys,
                std::span<uint64_t> scratch);

}  // namespace deltavol::spatial
