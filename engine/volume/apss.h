// The algebraic sphere fit of oriented points (APSS, Guennebaud & Gross 2007): a moving
// least-squares sphere (or plane) constrained by the normals, exact on planes and spheres. Sums
// are taken about the evaluation point x (coordinates relative to x, so s(0) = u0 is the value
// at x and nothing cancels far from the origin): s(y) = u0 + u . y + u4 |y|^2.
#pragma once

#include <cmath>

#include "common/geometry.h"

namespace deltavol::volume {

struct SphereSums {
  double sw = 0, spn = 0, spp = 0;
  Vec3 sp = Vec3::Zero(), sn = Vec3::Zero();

  // p relative to x (mm), n unit, w > 0.
  void Add(const Vec3& p, const Vec3& n, double w) {
    sw += w;
    sp += w * p;
    sn += w * n;
    spn += w * p.dot(n);
    spp += w * p.squaredNorm();
  }

  // The signed geometric distance from x to the fitted sphere or plane (positive on the normals'
  // side); false when the weights vanish or the fit degenerates. `radius`: the support's size.
  bool Value(double radius, double* value) const {
    if (!(sw > 1e-6)) return false;
    const Vec3 p = sp / sw, n = sn / sw;
    const double pn = spn / sw, pp = spp / sw;
    const double den = pp - p.squaredNorm();
    const double u4 = den > 1e-12 * (pp + 1e-12) ? 0.5 * (pn - p.dot(n)) / den : 0.0;
    const Vec3 u = n - 2 * u4 * p;
    const double u0 = -u.dot(p) - u4 * pp;
    // To the plane, or to the sphere of centre c = -u / 2 u4 and radius r
    // (s = u4 (|y - c|^2 - r^2)).
    const double un = u.norm();
    if (std::abs(u4) * radius < 1e-6 * un) {
      if (!(un > 0)) return false;
      *value = u0 / un;
      return true;
    }
    const Vec3 c = -u / (2 * u4);
    const double r2 = c.squaredNorm() - u0 / u4;
    if (!(r2 > 0)) return false;
    *value = (u4 > 0 ? 1.0 : -1.0) * (c.norm() - std::sqrt(r2));
    return true;
  }
};

}  // namespace deltavol::volume
