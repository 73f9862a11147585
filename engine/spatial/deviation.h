// Statistics of point-to-mesh distances (what `inspect --scan` prints before registration).
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace deltavol::spatial {

struct DeviationStats {
  uint64_t count = 0;  // finite distances used
  double mean = 0;     // signed, mm
  double stddev = 0;   // signed, mm
  double rms = 0;      // sqrt(mean(d^2)), mm
  double mean_abs = 0;
  double min = 0, max = 0;  // signed extremes
  // Percentiles of the signed distance at 1, 5, 25, 50, 75, 95, 99 %.
  std::array<double, 7> signed_percentiles{};
  // Percentiles of |d| at 50, 90, 95, 99 %.
  std::array<double, 4> abs_percentiles{};
  // Histogram of the signed distance over [-range, range] in `bins` equal bins; values outside
  // are counted in below / above. range = the 99th percentile of |d| (at least 1e-6 mm).
  double range = 0;
  std::vector<uint64_t> histogram;
  uint64_t below = 0, above = 0;
};

inline constexpr std::array<double, 7> kSignedPercentiles = {1, 5, 25, 50, 75, 95, 99};
inline constexpr std::array<double, 4> kAbsPercentiles = {50, 90, 95, 99};

// Non-finite values (points with no closest point) are skipped.
DeviationStats ComputeDeviation(std::span<const double> signed_distances, int bins = 20);

}  // namespace deltavol::spatial
