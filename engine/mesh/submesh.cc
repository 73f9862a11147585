#include "mesh/submesh.h"

namespace deltavol::mesh {

Submesh ExtractSubmesh(const TriangleMesh& parent, std::span<const int32_t> faces) {
  Submesh s;
  std::vector<int32_t> local(parent.vertices.size(), -1);
  for (int32_t f : faces) {
    Tri t;
    for (int k = 0; k < 3; ++k) {
      const int32_t v = parent.faces[f][k];
      if (local[v] < 0) {
        local[v] = static_cast<int32_t>(s.mesh.vertices.size());
        s.mesh.vertices.push_back(parent.vertices[v]);
        s.parent_vertex.push_back(v);
      }
      t[k] = local[v];
    }
    s.mesh.faces.push_back(t);
    s.parent_face.push_back(f);
  }
  return s;
}

}  // namespace deltavol::mesh
