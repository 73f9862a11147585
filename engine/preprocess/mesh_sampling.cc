#include "preprocess/mesh_sampling.h"

#include <cmath>
#include <random>

namespace deltavol::preprocess {

std::vector<Vec3> SampleSurface(const TriangleMesh& mesh, size_t count, uint32_t seed) {
  std::vector<Vec3> out;
  if (mesh.faces.empty() || count == 0) return out;
  std::vector<double> area(mesh.faces.size());
  double total = 0;
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    const Tri& t = mesh.faces[f];
    area[f] = 0.5 * (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                        .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]])
                        .norm();
    total += area[f];
  }
  if (!(total > 0)) return out;
  out.reserve(count + mesh.faces.size());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  double carry = 0;  // stratification: accumulated fractional share
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    carry += area[f] / total * static_cast<double>(count);
    const size_t n = static_cast<size_t>(carry);
    carry -= static_cast<double>(n);
    const Tri& t = mesh.faces[f];
    const Vec3 &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &c = mesh.vertices[t[2]];
    for (size_t k = 0; k < n; ++k) {
      double s = u(rng), w = u(rng);
      if (s + w > 1) s = 1 - s, w = 1 - w;
      out.push_back(a + s * (b - a) + w * (c - a));
    }
  }
  return out;
}

}  // namespace deltavol::preprocess
