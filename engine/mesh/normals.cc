#include "mesh/normals.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

namespace deltavol::mesh {
namespace {

Vec3 Normalized(const Vec3& v) {
  const double n = v.norm();
  return n > 0 ? Vec3(v / n) : Vec3::Zero();
}

Vec3 FaceCross(const TriangleMesh& m, const Tri& f) {
  return (m.vertices[f[1]] - m.vertices[f[0]]).cross(m.vertices[f[2]] - m.vertices[f[0]]);
}

// Interior angle of face f at its corner k.
double CornerAngle(const TriangleMesh& m, const Tri& f, int k) {
  const Vec3& p = m.vertices[f[k]];
  const Vec3 a = m.vertices[f[(k + 1) % 3]] - p;
  const Vec3 b = m.vertices[f[(k + 2) % 3]] - p;
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

}  // namespace

std::vector<Vec3> FaceNormals(const TriangleMesh& mesh) {
  std::vector<Vec3> n(mesh.faces.size());
  tbb::parallel_for(size_t(0), mesh.faces.size(),
                    [&](size_t f) { n[f] = Normalized(FaceCross(mesh, mesh.faces[f])); });
  return n;
}

std::vector<Vec3> VertexNormals(const TriangleMesh& mesh, const MeshTopology& topo) {
  std::vector<Vec3> n(mesh.vertices.size());
  // Gather through vertex->faces (no scatter, no atomics); |cross| = 2 * area.
  tbb::parallel_for(size_t(0), mesh.vertices.size(), [&](size_t v) {
    Vec3 s = Vec3::Zero();
    for (int32_t f : topo.vertex_faces.row(v)) s += FaceCross(mesh, mesh.faces[f]);
    n[v] = Normalized(s);
  });
  return n;
}

std::vector<std::array<Vec3, 3>> CornerNormals(const TriangleMesh& mesh, const MeshTopology& topo,
                                               double crease_deg) {
  const std::vector<Vec3> fn = FaceNormals(mesh);
  const double cos_crease = std::cos(crease_deg * M_PI / 180.0);
  std::vector<std::array<Vec3, 3>> out(mesh.faces.size());
  tbb::parallel_for(size_t(0), mesh.faces.size(), [&](size_t f) {
    for (int k = 0; k < 3; ++k) {
      const int32_t v = mesh.faces[f][k];
      Vec3 s = Vec3::Zero();
      for (int32_t g : topo.vertex_faces.row(v)) {
        if (fn[g].dot(fn[f]) < cos_crease) continue;
        const Tri& t = mesh.faces[g];
        const int j = t[0] == v ? 0 : (t[1] == v ? 1 : 2);
        const Vec3 a = mesh.vertices[t[(j + 1) % 3]] - mesh.vertices[v];
        const Vec3 b = mesh.vertices[t[(j + 2) % 3]] - mesh.vertices[v];
        s += std::atan2(a.cross(b).norm(), a.dot(b)) * fn[g];  // angle-weighted
      }
      out[f][k] = s.squaredNorm() > 0 ? Normalized(s) : fn[f];
    }
  });
  return out;
}

PseudoNormals ComputePseudoNormals(const TriangleMesh& mesh, const MeshTopology& topo) {
  PseudoNormals pn;
  pn.face = FaceNormals(mesh);
  pn.edge.resize(topo.edges.size());
  tbb::parallel_for(size_t(0), topo.edges.size(), [&](size_t e) {
    Vec3 s = Vec3::Zero();
    for (int32_t f : topo.edge_faces.row(e)) s += pn.face[f];
    pn.edge[e] = Normalized(s);
  });
  pn.vertex.resize(mesh.vertices.size());
  tbb::parallel_for(size_t(0), mesh.vertices.size(), [&](size_t v) {
    Vec3 s = Vec3::Zero();
    for (int32_t f : topo.vertex_faces.row(v)) {
      const Tri& t = mesh.faces[f];
      const int k = t[0] == static_cast<int32_t>(v) ? 0 : (t[1] == static_cast<int32_t>(v) ? 1 : 2);
      s += CornerAngle(mesh, t, k) * pn.face[f];
    }
    pn.vertex[v] = Normalized(s);
  });
  return pn;
}

}  // namespace deltavol::mesh
