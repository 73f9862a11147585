#include "volume/grid_box.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

namespace deltavol::volume {
namespace {

Aabb Grown(const Aabb& a, double r) {
  if (a.empty()) return a;
  Aabb out = a;
  out.min.array() -= r;
  out.max.array() += r;
  return out;
}

Aabb Merged(const Aabb& a, const Aabb& b) {
  Aabb out = a;
  if (!b.empty()) {
    out.Extend(b.min);
    out.Extend(b.max);
  }
  return out;
}

// Extends `out` by the part of triangle (a, b, c) inside `box`.
void ExtendByClipped(const Vec3& a, const Vec3& b, const Vec3& c, const Aabb& box, Aabb* out) {
  // A triangle clipped by six planes has at most 9 vertices.
  Vec3 poly[12] = {a, b, c}, next[12];
  int n = 3;
  for (int axis = 0; axis < 3 && n > 0; ++axis) {
    for (int side = 0; side < 2 && n > 0; ++side) {
      // Inside: sign * (p[axis] - bound) <= 0.
      const double bound = side == 0 ? box.max[axis] : box.min[axis];
      const double sign = side == 0 ? 1.0 : -1.0;
      int m = 0;
      for (int i = 0; i < n; ++i) {
        const Vec3& p = poly[i];
        const Vec3& q = poly[(i + 1) % n];
        const double dp = sign * (p[axis] - bound), dq = sign * (q[axis] - bound);
        if (dp <= 0) next[m++] = p;
        if ((dp < 0 && dq > 0) || (dp > 0 && dq < 0)) {
          Vec3 x = p + (dp / (dp - dq)) * (q - p);
          x[axis] = bound;  // exactly on the plane
          next[m++] = x;
        }
      }
      n = m;
      std::copy(next, next + m, poly);
    }
  }
  for (int i = 0; i < n; ++i) out->Extend(poly[i].cwiseMax(box.min).cwiseMin(box.max));
}

}  // namespace

Aabb ClippedSurfaceBounds(const TriangleMesh& mesh, const Aabb& box) {
  if (box.empty()) return Aabb{};
  return tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, mesh.faces.size(), 4096), Aabb{},
      [&](const tbb::blocked_range<size_t>& r, Aabb acc) {
        for (size_t f = r.begin(); f < r.end(); ++f) {
          const Tri& t = mesh.faces[f];
          const Vec3& a = mesh.vertices[t[0]];
          const Vec3& b = mesh.vertices[t[1]];
          const Vec3& c = mesh.vertices[t[2]];
          const Vec3 lo = a.cwiseMin(b).cwiseMin(c), hi = a.cwiseMax(b).cwiseMax(c);
          if ((hi.array() < box.min.array()).any() || (lo.array() > box.max.array()).any())
            continue;
          ExtendByClipped(a, b, c, box, &acc);
        }
        return acc;
      },
      [](const Aabb& a, const Aabb& b) { return Merged(a, b); });
}

Aabb DeltaBounds(const TriangleMesh& cad, std::span<const Vec3> below, const Aabb& limit,
                 double tangential, double normal) {
  const Aabb pts = ComputeAabb(below);
  if (pts.empty()) return Aabb{};
  const Aabb a = Intersection(Grown(pts, tangential), limit);
  if (a.empty()) return a;
  const Aabb held = Merged(pts, ClippedSurfaceBounds(cad, a));
  return Intersection(a, Grown(held, normal));
}

}  // namespace deltavol::volume
