#include "synth/shapes.h"

#include <cmath>
#include <map>
#include <utility>

namespace deltavol::synth {

TriangleMesh Box(const Vec3& a, const Vec3& b) {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    m.vertices.emplace_back((i & 1) ? b.x() : a.x(), (i & 2) ? b.y() : a.y(),
                            (i & 4) ? b.z() : a.z());
  }
  // Outward CCW quads (as corner ids), each split into two triangles.
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    m.faces.emplace_back(q[0], q[1], q[2]);
    m.faces.emplace_back(q[0], q[2], q[3]);
  }
  return m;
}

TriangleMesh IcoSphere(const Vec3& center, double radius, int levels) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  TriangleMesh m;
  for (const Vec3& v : {Vec3(-1, t, 0), Vec3(1, t, 0), Vec3(-1, -t, 0), Vec3(1, -t, 0),
                        Vec3(0, -1, t), Vec3(0, 1, t), Vec3(0, -1, -t), Vec3(0, 1, -t),
                        Vec3(t, 0, -1), Vec3(t, 0, 1), Vec3(-t, 0, -1), Vec3(-t, 0, 1)}) {
    m.vertices.push_back(v.normalized());
  }
  const int f[20][3] = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                        {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                        {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                        {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (const auto& x : f) m.faces.emplace_back(x[0], x[1], x[2]);
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      m.vertices.push_back((m.vertices[a] + m.vertices[b]).normalized());
      return mid[key] = static_cast<int>(m.vertices.size() - 1);
    };
    std::vector<Tri> next;
    for (const Tri& tri : m.faces) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]),
                c = midpoint(tri[2], tri[0]);
      next.emplace_back(tri[0], a, c);
      next.emplace_back(tri[1], b, a);
      next.emplace_back(tri[2], c, b);
      next.emplace_back(a, b, c);
    }
    m.faces = std::move(next);
  }
  for (Vec3& v : m.vertices) v = center + radius * v;
  return m;
}

TriangleMesh Cylinder(double radius, double height, int segments, int rings) {
  TriangleMesh m;
  for (int r = 0; r <= rings; ++r) {
    for (int s = 0; s < segments; ++s) {
      const double a = 2 * M_PI * s / segments;
      m.vertices.emplace_back(radius * std::cos(a), radius * std::sin(a), height * r / rings);
    }
  }
  auto id = [&](int r, int s) { return r * segments + (s % segments); };
  for (int r = 0; r < rings; ++r) {
    for (int s = 0; s < segments; ++s) {
      m.faces.emplace_back(id(r, s), id(r, s + 1), id(r + 1, s + 1));
      m.faces.emplace_back(id(r, s), id(r + 1, s + 1), id(r + 1, s));
    }
  }
  const int bottom = static_cast<int>(m.vertices.size());
  m.vertices.emplace_back(0, 0, 0);
  const int top = bottom + 1;
  m.vertices.emplace_back(0, 0, height);
  for (int s = 0; s < segments; ++s) {
    m.faces.emplace_back(bottom, id(0, s + 1), id(0, s));
    m.faces.emplace_back(top, id(rings, s), id(rings, s + 1));
  }
  return m;
}

TriangleMesh Torus(double R, double r, int nu, int nv, double rib, int ribs) {
  TriangleMesh m;
  for (int i = 0; i < nu; ++i) {
    const double u = 2 * M_PI * i / nu;
    const double rr = rib == 0 ? r : r * (1 + rib * std::cos(ribs * u));
    for (int j = 0; j < nv; ++j) {
      const double v = 2 * M_PI * j / nv;
      m.vertices.emplace_back((R + rr * std::cos(v)) * std::cos(u),
                              (R + rr * std::cos(v)) * std::sin(u), rr * std::sin(v));
    }
  }
  auto id = [&](int i, int j) { return (i % nu) * nv + (j % nv); };
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      m.faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
      m.faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
    }
  }
  return m;
}

}  // namespace deltavol::synth
