#include "spatial/point_triangle.h"

#include <algorithm>

namespace deltavol::spatial {
namespace {

TrianglePoint AtVertex(const Vec3& p, const Vec3& v, int k) {
  TrianglePoint r;
  r.point = v;
  r.bary = Vec3::Zero();
  r.bary[k] = 1;
  r.squared_distance = (p - v).squaredNorm();
  r.feature = Feature::kVertex;
  r.local_index = static_cast<uint8_t>(k);
  return r;
}

// Point on edge k (from corner k to corner k+1) at parameter t in (0,1).
TrianglePoint OnEdge(const Vec3& p, const Vec3& from, const Vec3& to, int k, double t) {
  TrianglePoint r;
  r.point = from + t * (to - from);
  r.bary = Vec3::Zero();
  r.bary[k] = 1 - t;
  r.bary[(k + 1) % 3] = t;
  r.squared_distance = (p - r.point).squaredNorm();
  r.feature = Feature::kEdge;
  r.local_index = static_cast<uint8_t>(k);
  return r;
}

// Closest point on segment (corner k -> corner k+1).
TrianglePoint ClosestOnSegment(const Vec3& p, const Vec3& from, const Vec3& to, int k) {
  const Vec3 d = to - from;
  const double len2 = d.squaredNorm();
  const double t = len2 > 0 ? (p - from).dot(d) / len2 : 0.0;
  if (t <= 0) return AtVertex(p, from, k);
  if (t >= 1) return AtVertex(p, to, (k + 1) % 3);
  return OnEdge(p, from, to, k, t);
}

TrianglePoint DegenerateTriangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3* v[3] = {&a, &b, &c};
  TrianglePoint best = ClosestOnSegment(p, a, b, 0);
  for (int k = 1; k < 3; ++k) {
    TrianglePoint r = ClosestOnSegment(p, *v[k], *v[(k + 1) % 3], k);
    if (r.squared_distance < best.squared_distance) best = r;
  }
  return best;
}

}  // namespace

TrianglePoint ClosestPointOnTriangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  // A triangle whose area is negligible against its edge lengths is treated as segments.
  const double cross2 = ab.cross(ac).squaredNorm();
  const double scale = std::max({ab.squaredNorm(), ac.squaredNorm(), (c - b).squaredNorm()});
  if (!(cross2 > 1e-24 * scale * scale)) return DegenerateTriangle(p, a, b, c);

  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return AtVertex(p, a, 0);
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return AtVertex(p, b, 1);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return OnEdge(p, a, b, 0, d1 / (d1 - d3));
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return AtVertex(p, c, 2);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return OnEdge(p, c, a, 2, 1 - d2 / (d2 - d6));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    return OnEdge(p, b, c, 1, (d4 - d3) / ((d4 - d3) + (d5 - d6)));
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  TrianglePoint r;
  r.point = a + ab * v + ac * w;
  r.bary = Vec3(1 - v - w, v, w);
  r.squared_distance = (p - r.point).squaredNorm();
  r.feature = Feature::kFace;
  r.local_index = 0;
  return r;
}

}  // namespace deltavol::spatial
