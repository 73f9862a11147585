// Shared helpers for the benchmarks: synthetic CAD-like parts and scan-like query points, timing.
#pragma once

#include <chrono>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "common/geometry.h"

namespace deltavol::bench {

// A closed, curved part with about `target_triangles` triangles: a torus whose tube radius is
// modulated (ribs), so the surface has both flat-ish and curved areas. Size ~200 mm.
TriangleMesh RibbedTorus(size_t target_triangles);

// Scan-like queries: points on random triangles (area-weighted) displaced along the normal by
// Gaussian noise of `sigma` mm, with a share of outliers within the bounding box. Shuffled.
std::vector<Vec3> ScanLikeQueries(const TriangleMesh& mesh, size_t n, double sigma,
                                  double outlier_share, uint32_t seed);

// Wall time of one run of fn (seconds).
double Seconds(const std::function<void()>& fn);

// Median of the values (the upper one of the middle two for an even count); v non-empty.
double Median(std::vector<double> v);

// Median wall time of `reps` runs of fn (seconds).
double MedianSeconds(int reps, const std::function<void()>& fn);

// Directory for benchmark scratch files (created).
std::string ScratchDir();

}  // namespace deltavol::bench
