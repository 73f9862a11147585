#include "volume/enclosed.h"

#include <algorithm>
#include <array>
#include <vector>

namespace deltavol::volume {
namespace {

// Whether max(a, b), both linear along an edge, stays >= 0 between two ends where it is: its
// minimum lies where a and b cross.
bool StaysOutside(float a0, float b0, float a1, float b1) {
  const double d0 = double{a0} - b0, d1 = double{a1} - b1;
  if ((d0 > 0) == (d1 > 0) || d0 == d1) return true;  // one field is the maximum all along
  const double t = d0 / (d0 - d1);
  return a0 + t * (double{a1} - a0) >= 0;
}

}  // namespace

uint64_t FillEnclosed(const NodeGrid& grid, std::span<float> a, std::span<float> b,
                      std::span<float> g) {
  const int* n = grid.n;
  // Floating material lies inside the delta's box: the flood runs in that box grown by a node,
  // from its faces (everything outside it is reached).
  int lo[3] = {n[0], n[1], n[2]}, hi[3] = {-1, -1, -1};
  for (int z = 0; z < n[2]; ++z) {
    for (int y = 0; y < n[1]; ++y) {
      for (int x = 0; x < n[0]; ++x) {
        if (!(g[grid.Index(x, y, z)] < 0)) continue;
        const int c[3] = {x, y, z};
        for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], c[k]), hi[k] = std::max(hi[k], c[k]);
      }
    }
  }
  if (hi[0] < 0) return 0;  // no delta
  for (int k = 0; k < 3; ++k) lo[k] = std::max(0, lo[k] - 1), hi[k] = std::min(n[k] - 1, hi[k] + 1);
  const int m[3] = {hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1};
  auto local = [&](int x, int y, int z) {
    return (int64_t{z - lo[2]} * m[1] + (y - lo[1])) * m[0] + (x - lo[0]);
  };
  auto on_face = [&](int x, int y, int z) {
    return x == lo[0] || y == lo[1] || z == lo[2] || x == hi[0] || y == hi[1] || z == hi[2];
  };
  std::vector<uint8_t> reached(static_cast<size_t>(int64_t{m[0]} * m[1] * m[2]), 0);
  std::vector<std::array<int, 3>> stack;
  for (int z = lo[2]; z <= hi[2]; ++z) {
    for (int y = lo[1]; y <= hi[1]; ++y) {
      for (int x = lo[0]; x <= hi[0]; ++x) {
        if (on_face(x, y, z) && g[grid.Index(x, y, z)] >= 0) {
          reached[local(x, y, z)] = 1, stack.push_back({x, y, z});
        }
      }
    }
  }
  while (!stack.empty()) {
    const auto [x, y, z] = stack.back();
    stack.pop_back();
    const int64_t i = grid.Index(x, y, z);
    for (const auto& o : kKuhnEdges) {
      for (const int sgn : {1, -1}) {
        const int xx = x + sgn * o[0], yy = y + sgn * o[1], zz = z + sgn * o[2];
        if (xx < lo[0] || yy < lo[1] || zz < lo[2] || xx > hi[0] || yy > hi[1] || zz > hi[2]) {
          continue;
        }
        const int64_t j = grid.Index(xx, yy, zz);
        uint8_t& r = reached[local(xx, yy, zz)];
        if (!r && g[j] >= 0 && StaysOutside(a[i], b[i], a[j], b[j])) {
          r = 1, stack.push_back({xx, yy, zz});
        }
      }
    }
  }
  uint64_t filled = 0;
  const float in = -static_cast<float>(grid.h);
  for (int z = lo[2]; z <= hi[2]; ++z) {
    for (int y = lo[1]; y <= hi[1]; ++y) {
      for (int x = lo[0]; x <= hi[0]; ++x) {
        const int64_t i = grid.Index(x, y, z);
        if (reached[local(x, y, z)] || g[i] < 0) continue;
        a[i] = std::min(a[i], in);
        b[i] = g[i] = in;
        ++filled;
      }
    }
  }
  return filled;
}

}  // namespace deltavol::volume
