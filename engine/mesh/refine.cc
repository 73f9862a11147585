#include "mesh/refine.h"

#include <algorithm>
#include <cmath>

#include "mesh/topology.h"

namespace deltavol::mesh {

double MaxEdgeLength(const TriangleMesh& m) {
  double e = 0;
  for (const Tri& f : m.faces) {
    for (int k = 0; k < 3; ++k) e = std::max(e, (m.vertices[f[k]] - m.vertices[f[(k + 1) % 3]]).norm());
  }
  return e;
}

StatusOr<TriangleMesh> RefineLongEdges(const TriangleMesh& in, double max_edge, size_t max_faces) {
  if (!(max_edge > 0)) return InvalidArgumentError("refine: max_edge must be > 0");
  TriangleMesh m = in;
  for (int pass = 0; pass < 64; ++pass) {
    const MeshTopology topo = BuildTopology(m);
    std::vector<int32_t> mid(topo.edges.size(), -1);
    size_t splits = 0;
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      const Vec3& a = m.vertices[topo.edges[e][0]];
      const Vec3& b = m.vertices[topo.edges[e][1]];
      if ((a - b).norm() <= max_edge) continue;
      mid[e] = static_cast<int32_t>(m.vertices.size());
      m.vertices.push_back(0.5 * (a + b));
      ++splits;
    }
    if (splits == 0) return m;
    std::vector<Tri> faces;
    faces.reserve(m.faces.size() * 2);
    for (size_t f = 0; f < m.faces.size(); ++f) {
      const Tri t = m.faces[f];
      int32_t s[3];  // midpoint of edge k = (t[k], t[k+1]), or -1
      int n = 0;
      for (int k = 0; k < 3; ++k) {
        s[k] = mid[topo.face_edges[f][k]];
        n += s[k] >= 0;
      }
      if (n == 0) {
        faces.push_back(t);
      } else if (n == 3) {
        faces.emplace_back(t[0], s[0], s[2]);
        faces.emplace_back(s[0], t[1], s[1]);
        faces.emplace_back(s[2], s[1], t[2]);
        faces.emplace_back(s[0], s[1], s[2]);
      } else if (n == 1) {
        const int k = s[0] >= 0 ? 0 : (s[1] >= 0 ? 1 : 2);  // split edge (t[k], t[k+1])
        faces.emplace_back(t[k], s[k], t[(k + 2) % 3]);
        faces.emplace_back(s[k], t[(k + 1) % 3], t[(k + 2) % 3]);
      } else {
        const int k = s[0] < 0 ? 0 : (s[1] < 0 ? 1 : 2);  // the unsplit edge (t[k], t[k+1])
        const int32_t a = t[k], b = t[(k + 1) % 3], c = t[(k + 2) % 3];
        const int32_t mbc = s[(k + 1) % 3], mca = s[(k + 2) % 3];
        faces.emplace_back(mbc, c, mca);
        // Quad a, b, mbc, mca: split along its shorter diagonal.
        if ((m.vertices[a] - m.vertices[mbc]).norm() <= (m.vertices[b] - m.vertices[mca]).norm()) {
          faces.emplace_back(a, b, mbc);
          faces.emplace_back(a, mbc, mca);
        } else {
          faces.emplace_back(a, b, mca);
          faces.emplace_back(b, mbc, mca);
        }
      }
    }
    m.faces = std::move(faces);
    if (m.faces.size() > max_faces) {
      return ResourceExhaustedError("refine: more than " + std::to_string(max_faces) +
                                    " triangles needed for edges of " + std::to_string(max_edge) + " mm");
    }
  }
  return m;
}

}  // namespace deltavol::mesh
