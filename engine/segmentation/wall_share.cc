#include "segmentation/wall_share.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace deltavol::segmentation {

double SteepPointShare(std::span<const Vec3> projections, std::span<const double> depths,
                       double cell_mm, double wall_deg, double sigma_mm) {
  const size_t n = std::min(projections.size(), depths.size());
  if (n < 2 || !(cell_mm > 0) || !std::isfinite(cell_mm)) return 0;
  // Cells by sorting (cell, point) keys: no hash, the same order on any input order.
  std::vector<std::pair<std::array<int64_t, 3>, uint32_t>> keyed;
  keyed.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    if (!projections[i].allFinite() || !std::isfinite(depths[i])) continue;
    std::array<int64_t, 3> c;
    for (int a = 0; a < 3; ++a) {
      c[a] = static_cast<int64_t>(std::floor(projections[i][a] / cell_mm));
    }
    keyed.emplace_back(c, static_cast<uint32_t>(i));
  }
  if (keyed.size() < 2) return 0;
  std::sort(keyed.begin(), keyed.end());
  const double span_limit =
      std::sqrt(3.0) * cell_mm * std::tan(wall_deg * M_PI / 180) + 6 * std::max(sigma_mm, 0.0);
  size_t steep = 0;
  for (size_t i = 0; i < keyed.size();) {
    size_t j = i;
    double lo = depths[keyed[i].second], hi = lo;
    while (j < keyed.size() && keyed[j].first == keyed[i].first) {
      lo = std::min(lo, depths[keyed[j].second]);
      hi = std::max(hi, depths[keyed[j].second]);
      ++j;
    }
    if (hi - lo > span_limit) steep += j - i;
    i = j;
  }
  return static_cast<double>(steep) / static_cast<double>(keyed.size());
}

}  // namespace deltavol::segmentation
