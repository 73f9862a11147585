#include "common/geometry.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <cmath>

namespace deltavol {

Status ValidateMesh(const TriangleMesh& mesh) {
  const int64_t nv = static_cast<int64_t>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (mesh.faces[f][k] < 0 || mesh.faces[f][k] >= nv) {
        return InvalidArgumentError("face " + std::to_string(f) + " references vertex " +
                                    std::to_string(mesh.faces[f][k]) + " of " + std::to_string(nv));
      }
    }
  }
  return ValidatePoints(mesh.vertices, "vertex");
}

Status ValidatePoints(std::span<const Vec3> points, const char* what) {
  for (size_t v = 0; v < points.size(); ++v) {
    if (!points[v].allFinite()) {
      return InvalidArgumentError(std::string(what) + " " + std::to_string(v) +
                                  " has a NaN or infinite coordinate");
    }
    if (points[v].cwiseAbs().maxCoeff() > kMaxCoordinateMm) {
      return InvalidArgumentError(std::string(what) + " " + std::to_string(v) +
                                  " lies beyond 1e9 mm of the origin (a parse or unit error?)");
    }
  }
  return OkStatus();
}

double SolidAngle(const Vec3& a0, const Vec3& b0, const Vec3& c0, const Vec3& x) {
  const Vec3 a = a0 - x, b = b0 - x, c = c0 - x;
  const double la = a.norm(), lb = b.norm(), lc = c.norm();
  return 2.0 * std::atan2(a.dot(b.cross(c)),
                          la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la);
}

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

Aabb Intersection(const Aabb& a, const Aabb& b) {
  Aabb out;
  out.min = a.min.cwiseMax(b.min);
  out.max = a.max.cwiseMin(b.max);
  if (!(out.min.array() <= out.max.array()).all()) return Aabb{};
  return out;
}

}  // namespace deltavol
