#include "spatial/morton.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <vector>

#include "common/memory.h"
#include "spatial/closest_point_index.h"

namespace deltavol::spatial {
namespace {

constexpr int kBitsPerAxis = 10;  // a 1024^3 grid over the points' bounding box
constexpr int kDigitBits = 10;    // three stable counting-sort passes over 30-bit codes
constexpr size_t kBuckets = size_t(1) << kDigitBits;
constexpr size_t kChunk = 32768;  // keys per counting chunk

// Spreads the low 10 bits of x so that there are two zero bits between each.
uint32_t Spread3(uint32_t x) {
  x &= 0x3ff;
  x = (x | x << 16) & 0x30000ff;
  x = (x | x << 8) & 0x300f00f;
  x = (x | x << 4) & 0x30c30c3;
  x = (x | x << 2) & 0x9249249;
  return x;
}

// One stable counting-sort pass of `in` into `out` by the digit at bit `shift` of the keys.
// Chunks are counted in parallel; each chunk's keys go, in order, after those of the chunks
// before it, which keeps the pass stable.
void CountingPass(std::span<const uint64_t> in, std::span<uint64_t> out, int shift) {
  const size_t n = in.size();
  const size_t chunks = (n + kChunk - 1) / kChunk;
  std::vector<std::array<uint32_t, kBuckets>> start(chunks);
  auto digit = [shift](uint64_t key) { return (key >> shift) & (kBuckets - 1); };
  tbb::parallel_for(size_t(0), chunks, [&](size_t c) {
    start[c].fill(0);
    for (size_t i = c * kChunk; i < std::min(n, (c + 1) * kChunk); ++i) ++start[c][digit(in[i])];
  });
  uint32_t running = 0;
  for (size_t d = 0; d < kBuckets; ++d) {
    for (size_t c = 0; c < chunks; ++c) {
      const uint32_t count = start[c][d];
      start[c][d] = running;
      running += count;
    }
  }
  tbb::parallel_for(size_t(0), chunks, [&](size_t c) {
    auto& next = start[c];
    for (size_t i = c * kChunk; i < std::min(n, (c + 1) * kChunk); ++i) {
      out[next[digit(in[i])]++] = in[i];
    }
  });
}

}  // namespace

void MortonSort(std::span<const Vec3> points, std::span<uint64_t> keys,
                std::span<uint64_t> scratch) {
  const Aabb box = ComputeAabb(points);
  const Vec3 ext = box.extent();
  const double span = std::max({ext.x(), ext.y(), ext.z(), 1e-300});
  const double scale = double((1u << kBitsPerAxis) - 1) / span;
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    const Vec3 q = (points[i] - box.min) * scale;
    auto cell = [](double v) {
      return v >= 0 ? (v <= 1023 ? static_cast<uint32_t>(v) : 1023u) : 0u;
    };
    const uint64_t code =
        Spread3(cell(q.x())) | Spread3(cell(q.y())) << 1 | Spread3(cell(q.z())) << 2;
    scratch[i] = code << 32 | i;
  });
  // Three passes: scratch -> keys -> scratch -> keys.
  CountingPass(scratch, keys, 32);
  CountingPass(keys, scratch, 32 + kDigitBits);
  CountingPass(scratch, keys, 32 + 2 * kDigitBits);
}

std::vector<uint32_t> MortonOrder(std::span<const Vec3> points) {
  std::vector<uint64_t> keys, scratch;
  ResizeLarge(&keys, points.size());
  ResizeLarge(&scratch, points.size());
  MortonSort(points, keys, scratch);
  std::vector<uint32_t> order(points.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<uint32_t>(keys[k]);
  return order;
}

}  // namespace deltavol::spatial
