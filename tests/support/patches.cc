#include "support/patches.h"

#include <cmath>
#include <random>

namespace deltavol::testing {

mesh::Submesh FlatPatch(int n, double h) {
  mesh::Submesh s;
  for (int j = 0; j <= n; ++j) {
    for (int i = 0; i <= n; ++i) s.mesh.vertices.emplace_back(i * h, j * h, 0);
  }
  auto id = [&](int i, int j) { return j * (n + 1) + i; };
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const bool towards = (i < n / 2) == (j < n / 2);
      if (towards) {
        s.mesh.faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
        s.mesh.faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
      } else {
        s.mesh.faces.emplace_back(id(i, j), id(i + 1, j), id(i, j + 1));
        s.mesh.faces.emplace_back(id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
      }
    }
  }
  for (size_t v = 0; v < s.mesh.vertices.size(); ++v) s.parent_vertex.push_back(int32_t(v));
  for (size_t f = 0; f < s.mesh.faces.size(); ++f) s.parent_face.push_back(int32_t(f));
  return s;
}

std::vector<Vec3> PointsAtDepth(double extent, double depth, int n) {
  std::vector<Vec3> p;
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i)
      p.emplace_back((i + 0.5) * extent / n, (j + 0.5) * extent / n, -depth);
  }
  return p;
}

std::vector<Vec3> SineBumpPoints(bool with_hole) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(0, 5);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> pts;
  for (int i = 0; i < 20000; ++i) {
    const double x = u(rng), y = u(rng);
    if (with_hole && std::abs(x - 2.5) < 0.6 && std::abs(y - 2.5) < 0.6) continue;
    pts.emplace_back(x, y, -0.3 * std::sin(M_PI * x / 5) * std::sin(M_PI * y / 5) + noise(rng));
  }
  return pts;
}

}  // namespace deltavol::testing
