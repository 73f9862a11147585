// Points sampled on a mesh surface (paper Sec. 4.1: P_sampling, the ICP target).
#pragma once

#include <cstdint>
#include <vector>

#include "common/geometry.h"

namespace deltavol::preprocess {

// `count` points, uniformly distributed by area (stratified: every face gets floor or ceil of
// its share), deterministic for a given seed. Mesh frame, mm.
std::vector<Vec3> SampleSurface(const TriangleMesh& mesh, size_t count, uint32_t seed = 1);

}  // namespace deltavol::preprocess
