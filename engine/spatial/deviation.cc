#include "spatial/deviation.h"

#include <algorithm>
#include <cmath>

namespace deltavol::spatial {
namespace {

// Linear-interpolated percentile of sorted values (p in [0, 100]).
double Percentile(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) return 0;
  const double pos = p / 100.0 * static_cast<double>(sorted.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (pos - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}

}  // namespace

DeviationStats ComputeDeviation(std::span<const double> signed_distances, int bins) {
  DeviationStats s;
  std::vector<double> d;
  d.reserve(signed_distances.size());
  for (double v : signed_distances) {
    if (std::isfinite(v)) d.push_back(v);
  }
  s.count = d.size();
  bins = std::max(bins, 1);
  s.histogram.assign(bins, 0);
  if (d.empty()) return s;
  double sum = 0, sum2 = 0, sum_abs = 0;
  for (double v : d) {
    sum += v;
    sum2 += v * v;
    sum_abs += std::abs(v);
  }
  const double n = static_cast<double>(d.size());
  s.mean = sum / n;
  s.rms = std::sqrt(sum2 / n);
  s.mean_abs = sum_abs / n;
  s.stddev = std::sqrt(std::max(0.0, sum2 / n - s.mean * s.mean));
  std::vector<double> abs_d(d.size());
  std::transform(d.begin(), d.end(), abs_d.begin(), [](double v) { return std::abs(v); });
  std::sort(d.begin(), d.end());
  std::sort(abs_d.begin(), abs_d.end());
  s.min = d.front();
  s.max = d.back();
  for (size_t i = 0; i < kSignedPercentiles.size(); ++i) {
    s.signed_percentiles[i] = Percentile(d, kSignedPercentiles[i]);
  }
  for (size_t i = 0; i < kAbsPercentiles.size(); ++i) {
    s.abs_percentiles[i] = Percentile(abs_d, kAbsPercentiles[i]);
  }
  s.range = std::max(s.abs_percentiles[3], 1e-6);
  const double width = 2 * s.range / bins;
  for (double v : d) {
    if (v < -s.range) {
      ++s.below;
    } else if (v > s.range) {
      ++s.above;
    } else {
      const int b = std::min(bins - 1, static_cast<int>((v + s.range) / width));
      ++s.histogram[b];
    }
  }
  return s;
}

}  // namespace deltavol::spatial
