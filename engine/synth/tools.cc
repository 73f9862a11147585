#include "synth/tools.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <tbb/parallel_for.h>

namespace deltavol::synth {
namespace {

Aabb Intersect(const Aabb& a, const Aabb& b) {
  Aabb r;
  r.min = a.min.cwiseMax(b.min);
  r.max = a.max.cwiseMin(b.max);
  return r;
}

// The ray's parameter range inside the box (slab test), within [0, t_max].
bool ClipToBox(const Aabb& box, const Vec3& o, const Vec3& d, double t_max, double* t0, double* t1) {
  double lo = 0, hi = t_max;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-300) {
      if (o[a] < box.min[a] || o[a] > box.max[a]) return false;
      continue;
    }
    double ta = (box.min[a] - o[a]) / d[a], tb = (box.max[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    lo = std::max(lo, ta);
    hi = std::min(hi, tb);
  }
  *t0 = lo;
  *t1 = hi;
  return hi > lo;
}

}  // namespace

bool BallTool::Interval(const Vec3& o, const Vec3& d, double t_max, double* t0, double* t1) const {
  const Vec3 oc = o - c_;
  const double b = oc.dot(d), cc = oc.squaredNorm() - r_ * r_;
  const double disc = b * b - cc;
  if (disc <= 0) return false;
  const double s = std::sqrt(disc);
  *t0 = std::max(0.0, -b - s);
  *t1 = std::min(t_max, -b + s);
  return *t1 > *t0;
}

Aabb BallTool::Bounds(const Aabb& clip) const {
  Aabb b;
  b.min = c_ - Vec3::Constant(r_);
  b.max = c_ + Vec3::Constant(r_);
  return Intersect(b, clip);
}

PocketTool::PocketTool(const PocketShape& s, const Aabb& limit)
    : s_(s), tan_(std::tan(s.draft_deg * M_PI / 180)), cos_(std::cos(s.draft_deg * M_PI / 180)) {
  double top = 0;
  for (int k = 0; k < 8; ++k) {
    const Vec3 c((k & 1) ? limit.max.x() : limit.min.x(), (k & 2) ? limit.max.y() : limit.min.y(),
                 (k & 4) ? limit.max.z() : limit.min.z());
    top = std::max(top, (c - s.o).dot(s.w));
  }
  const double grow = (top + s.depth) * tan_;
  for (int k = 0; k < 8; ++k) {
    const double x = (k & 1 ? 1 : -1) * (s.a + grow), y = (k & 2 ? 1 : -1) * (s.b + grow);
    const double z = k & 4 ? top : -s.depth;
    box_.Extend(s.o + x * s.u + y * s.v + z * s.w);
  }
  box_ = Intersect(box_, limit);
}

double PocketTool::Phi(const Vec3& p) const {
  const Vec3 q = p - s_.o;
  const double x = std::abs(q.dot(s_.u)), y = std::abs(q.dot(s_.v)), z = q.dot(s_.w);
  const double grow = std::max(0.0, z + s_.depth) * tan_;
  const double ai = s_.a + grow - s_.rf, bi = s_.b + grow - s_.rf;
  const double ri = std::clamp(s_.r + grow - s_.rf, 0.0, std::min(ai, bi));
  const double qx = x - (ai - ri), qy = y - (bi - ri);
  const double d2 = (std::hypot(std::max(qx, 0.0), std::max(qy, 0.0)) +
                     std::min(std::max(qx, qy), 0.0) - ri) * cos_;
  const double fz = (s_.rf - s_.depth) - z;  // > 0 below the inner floor
  const double inner = std::hypot(std::max(d2, 0.0), std::max(fz, 0.0)) + std::min(std::max(d2, fz), 0.0);
  return inner - s_.rf;
}

bool PocketTool::Interval(const Vec3& o, const Vec3& d, double t_max, double* t0, double* t1) const {
  double lo, hi;
  if (!ClipToBox(box_, o, d, t_max, &lo, &hi)) return false;
  auto f = [&](double t) { return Phi(o + t * d); };
  // The tool is convex: Phi along the ray is unimodal; golden-section search for its minimum.
  const double g = 0.5 * (std::sqrt(5.0) - 1);
  double a = lo, b = hi, c = b - g * (b - a), e = a + g * (b - a);
  double fc = f(c), fe = f(e);
  for (int it = 0; it < 200 && b - a > 1e-9; ++it) {
    if (fc < fe) {
      b = e, e = c, fe = fc, c = b - g * (b - a), fc = f(c);
    } else {
      a = c, c = e, fc = fe, e = a + g * (b - a), fe = f(e);
    }
    if (std::min(fc, fe) < 0) break;  // inside found: the roots lie on either side
  }
  const double tm = fc < fe ? c : e;
  if (!(f(tm) < 0)) return false;
  auto root = [&](double in, double out) {  // f(in) < 0 <= f(out)
    for (int it = 0; it < 100 && std::abs(out - in) > 1e-10; ++it) {
      const double m = 0.5 * (in + out);
      (f(m) < 0 ? in : out) = m;
    }
    return 0.5 * (in + out);
  };
  *t0 = f(lo) < 0 ? lo : root(tm, lo);
  *t1 = f(hi) < 0 ? hi : root(tm, hi);
  return *t1 > *t0;
}

Vec3 PocketTool::Normal(const Vec3& p) const {
  const double e = 1e-5;
  Vec3 g;
  for (int a = 0; a < 3; ++a) {
    Vec3 dp = Vec3::Zero();
    dp[a] = e;
    g[a] = Phi(p + dp) - Phi(p - dp);
  }
  return g.norm() > 0 ? Vec3(g.normalized()) : s_.w;
}

Aabb PocketTool::Bounds(const Aabb& clip) const { return Intersect(box_, clip); }

double ToolVolumeInMesh(const spatial::RayCaster& rc, const Tool& tool, const Vec3& axis, int n) {
  const Vec3 ax = axis.normalized();
  const Vec3 e1 = ax.unitOrthogonal(), e2 = ax.cross(e1);
  Aabb part = ComputeAabb(rc.mesh().vertices);
  part.min -= Vec3::Constant(1);
  part.max += Vec3::Constant(1);
  const Aabb tb = tool.Bounds(part);
  if (tb.empty()) return 0;
  double u0 = 1e300, u1 = -1e300, v0 = 1e300, v1 = -1e300, s0 = 1e300, s1 = -1e300;
  for (int k = 0; k < 8; ++k) {
    const Vec3 c((k & 1) ? tb.max.x() : tb.min.x(), (k & 2) ? tb.max.y() : tb.min.y(),
                 (k & 4) ? tb.max.z() : tb.min.z());
    u0 = std::min(u0, c.dot(e1)), u1 = std::max(u1, c.dot(e1));
    v0 = std::min(v0, c.dot(e2)), v1 = std::max(v1, c.dot(e2));
    const Vec3 m((k & 1) ? part.max.x() : part.min.x(), (k & 2) ? part.max.y() : part.min.y(),
                 (k & 4) ? part.max.z() : part.min.z());
    s0 = std::min(s0, m.dot(ax)), s1 = std::max(s1, m.dot(ax));
  }
  const double hu = (u1 - u0) / n, hv = (v1 - v0) / n, length = s1 - s0 + 2;
  std::vector<double> rows(n, 0);
  tbb::parallel_for(0, n, [&](int i) {
    double acc = 0;
    for (int j = 0; j < n; ++j) {
      // From outside the part's box, so the crossings' parity alone gives the solid.
      const Vec3 o = (u0 + (i + 0.5) * hu) * e1 + (v0 + (j + 0.5) * hv) * e2 + (s0 - 1) * ax;
      double t0, t1;
      if (!tool.Interval(o, ax, length, &t0, &t1)) continue;
      const auto hits = rc.AllHits(o, ax, length);
      bool inside = false;
      double prev = 0;
      for (const auto& h : hits) {
        if (inside) acc += std::max(0.0, std::min(h.t, t1) - std::max(prev, t0));
        inside = !inside;
        prev = h.t;
      }
    }
    rows[i] = acc;
  });
  double total = 0;
  for (double r : rows) total += r;
  return total * hu * hv;
}

}  // namespace deltavol::synth
