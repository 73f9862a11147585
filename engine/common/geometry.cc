#include "common/geometry.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

namespace deltavol {

Aabb ComputeAabb(std::span<const Vec3> points) {
  return tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, points.size(), 1 << 14), Aabb(),
      [&](const tbb::blocked_range<size_t>& r, Aabb box) {
        for (size_t i = r.begin(); i != r.end(); ++i) box.Extend(points[i]);
        return box;
      },
      [](Aabb a, const Aabb& b) {
        if (!b.empty()) {
          a.Extend(b.min);
          a.Extend(b.max);
        }
        return a;
      });
}

}  // namespace deltavol
