#include <algorithm>
#include <numeric>

#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include "spatial/closest_point_index.h"

namespace deltavol::spatial {
namespace {

// Spreads the low 21 bits of x so that there are two zero bits between each.
uint64_t Spread3(uint64_t x) {
  x &= 0x1fffff;
  x = (x | x << 32) & 0x1f00000000ffffull;
  x = (x | x << 16) & 0x1f0000ff0000ffull;
  x = (x | x << 8) & 0x100f00f00f00f00full;
  x = (x | x << 4) & 0x10c30c30c30c30c3ull;
  x = (x | x << 2) & 0x1249249249249249ull;
  return x;
}

}  // namespace

std::vector<uint32_t> MortonOrder(std::span<const Vec3> points) {
  const Aabb box = ComputeAabb(points);
  const Vec3 ext = box.extent();
  const double span = std::max({ext.x(), ext.y(), ext.z(), 1e-300});
  const double scale = double((1u << 21) - 1) / span;
  struct Keyed {
    uint64_t code;
    uint32_t index;
    bool operator<(const Keyed& o) const { return code != o.code ? code < o.code : index < o.index; }
  };
  std::vector<Keyed> keys(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    const Vec3 q = (points[i] - box.min) * scale;
    keys[i] = {Spread3(static_cast<uint64_t>(q.x())) | Spread3(static_cast<uint64_t>(q.y())) << 1 |
                   Spread3(static_cast<uint64_t>(q.z())) << 2,
               static_cast<uint32_t>(i)};
  });
  tbb::parallel_sort(keys.begin(), keys.end());
  std::vector<uint32_t> order(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) { order[i] = keys[i].index; });
  return order;
}

}  // namespace deltavol::spatial
