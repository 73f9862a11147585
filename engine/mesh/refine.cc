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

namespace {

// One pass: every edge with split[e] gets its midpoint (appended after the existing vertices)
// and each face is re-triangulated by the number of its split edges (1: two triangles, 2:
// three, 3: four), so neighbours stay conforming and orientation is kept.
// *origin (optional): for each new face, the index of the face it came from.
void SplitMarkedEdges(const MeshTopology& topo, const std::vector<uint8_t>& split,
                      TriangleMesh* m, std::vector<int32_t>* origin = nullptr) {
  std::vector<int32_t> mid(topo.edges.size(), -1);
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    if (!split[e]) continue;
    mid[e] = static_cast<int32_t>(m->vertices.size());
    m->vertices.push_back(0.5 * (m->vertices[topo.edges[e][0]] + m->vertices[topo.edges[e][1]]));
  }
  std::vector<Tri> faces;
  faces.reserve(m->faces.size() * 2);
  if (origin) origin->clear();
  for (size_t f = 0; f < m->faces.size(); ++f) {
    const Tri t = m->faces[f];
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
      if ((m->vertices[a] - m->vertices[mbc]).norm() <= (m->vertices[b] - m->vertices[mca]).norm()) {
        faces.emplace_back(a, b, mbc);
        faces.emplace_back(a, mbc, mca);
      } else {
        faces.emplace_back(a, b, mca);
        faces.emplace_back(b, mbc, mca);
      }
    }
    if (origin) origin->resize(faces.size(), static_cast<int32_t>(f));  // the faces of f
  }
  m->faces = std::move(faces);
}

}  // namespace

StatusOr<TriangleMesh> RefineLongEdges(const TriangleMesh& in, double max_edge, size_t max_faces) {
  if (!(max_edge > 0)) return InvalidArgumentError("refine: max_edge must be > 0");
  TriangleMesh m = in;
  for (int pass = 0; pass < 64; ++pass) {
    const MeshTopology topo = BuildTopology(m);
    std::vector<uint8_t> split(topo.edges.size(), 0);
    size_t splits = 0;
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      const Vec3& a = m.vertices[topo.edges[e][0]];
      const Vec3& b = m.vertices[topo.edges[e][1]];
      split[e] = (a - b).norm() > max_edge;
      splits += split[e];
    }
    if (splits == 0) return m;
    SplitMarkedEdges(topo, split, &m);
    if (m.faces.size() > max_faces) {
      return ResourceExhaustedError("refine: more than " + std::to_string(max_faces) +
                                    " triangles needed for edges of " + std::to_string(max_edge) +
                                    " mm");
    }
  }
  return m;
}

Submesh SplitPinchEdges(const Submesh& in, size_t* splits) {
  Submesh out = in;
  size_t total = 0;
  // A split's midpoint is internal, so one pass removes every pinch edge; a second pass is a
  // guard for meshes that are not manifold around the split edges.
  for (int pass = 0; pass < 2; ++pass) {
    const MeshTopology topo = BuildTopology(out.mesh);
    std::vector<uint8_t> split(topo.edges.size(), 0);
    size_t n = 0;
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      split[e] = topo.edge_faces.row(static_cast<int32_t>(e)).size() == 2 &&
                 topo.boundary_vertex[topo.edges[e][0]] && topo.boundary_vertex[topo.edges[e][1]];
      n += split[e];
    }
    if (n == 0) break;
    std::vector<int32_t> origin;
    SplitMarkedEdges(topo, split, &out.mesh, &origin);
    out.parent_vertex.resize(out.mesh.vertices.size(), -1);
    std::vector<int32_t> parent(origin.size(), -1);
    for (size_t f = 0; f < origin.size(); ++f) {
      if (static_cast<size_t>(origin[f]) < out.parent_face.size()) {
        parent[f] = out.parent_face[origin[f]];
      }
    }
    out.parent_face = std::move(parent);
    total += n;
  }
  if (splits) *splits = total;
  return out;
}

}  // namespace deltavol::mesh
