#include "spatial/crop.h"

#include <tbb/parallel_for.h>

#include <algorithm>

namespace deltavol::spatial {

std::vector<Vec3> PointsInBox(std::span<const Vec3> points, const Vec3& lo, const Vec3& hi) {
  constexpr size_t kBlock = 1 << 14;
  std::vector<std::vector<Vec3>> blocks((points.size() + kBlock - 1) / kBlock);
  tbb::parallel_for(size_t{0}, blocks.size(), [&](size_t b) {
    for (size_t i = b * kBlock; i < std::min(points.size(), (b + 1) * kBlock); ++i) {
      const Vec3& p = points[i];
      if ((p.array() >= lo.array()).all() && (p.array() <= hi.array()).all()) {
        blocks[b].push_back(p);
      }
    }
  });
  std::vector<Vec3> out;
  for (const auto& b : blocks) out.insert(out.end(), b.begin(), b.end());
  return out;
}

}  // namespace deltavol::spatial
