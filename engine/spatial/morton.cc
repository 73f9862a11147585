#include <algorithm>

#include <tbb/parallel_for.h>

#include "spatial/closest_point_index.h"

namespace deltavol::spatial {
namespace {

constexpr int kBitsPerAxis = 10;  // a 1024^3 grid over the points' bounding box
constexpr int kDigitBits = 15;    // two stable counting-sort passes over 30-bit codes

// Spreads the low 10 bits of x so that there are two zero bits between each.
uint32_t Spread3(uint32_t x) {
  x &= 0x3ff;
  x = (x | x << 16) & 0x30000ff;
  x = (x | x << 8) & 0x300f00f;
  x = (x | x << 4) & 0x30c30c3;
  x = (x | x << 2) & 0x9249249;
  return x;
}

// One stable counting-sort pass of `in` by digit `shift` of codes[]: LSD radix sort.
void CountingPass(const std::vector<uint32_t>& codes, const std::vector<uint32_t>& in,
                  std::vector<uint32_t>* out, int shift) {
  std::vector<uint32_t> count((1u << kDigitBits) + 1, 0);
  const uint32_t mask = (1u << kDigitBits) - 1;
  for (uint32_t i : in) ++count[((codes[i] >> shift) & mask) + 1];
  for (size_t d = 1; d < count.size(); ++d) count[d] += count[d - 1];
  for (uint32_t i : in) (*out)[count[(codes[i] >> shift) & mask]++] = i;
}

}  // namespace

std::vector<uint32_t> MortonOrder(std::span<const Vec3> points) {
  const Aabb box = ComputeAabb(points);
  const Vec3 ext = box.extent();
  const double span = std::max({ext.x(), ext.y(), ext.z(), 1e-300});
  const double scale = double((1u << kBitsPerAxis) - 1) / span;
  std::vector<uint32_t> codes(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    const Vec3 q = (points[i] - box.min) * scale;
    // NaN and out-of-range coordinates go to the border cells (no cast of NaN to an integer).
    auto cell = [](double v) { return v >= 0 ? (v <= 1023 ? static_cast<uint32_t>(v) : 1023u) : 0u; };
    codes[i] = Spread3(cell(q.x())) | Spread3(cell(q.y())) << 1 | Spread3(cell(q.z())) << 2;
  });
  std::vector<uint32_t> order(points.size()), tmp(points.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<uint32_t>(i);
  CountingPass(codes, order, &tmp, 0);
  CountingPass(codes, tmp, &order, kDigitBits);
  return order;
}

}  // namespace deltavol::spatial
