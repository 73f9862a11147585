// Adjacency of an indexed triangle mesh in compressed (CSR) form: the element / edge / node
// structure of the paper's Fig. 11 (Sec. 4.4), built in parallel.
//
// Half-edge k of face f runs from faces[f][k] to faces[f][(k+1)%3]; face_edges[f][k] is its
// undirected edge. An edge with one face is a boundary edge (its nodes are boundary nodes, kept
// fixed by the offset of Algorithm 1); with more than two faces it is non-manifold. A manifold
// edge is consistently oriented when its two half-edges run in opposite directions.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"

namespace deltavol::mesh {

// Compressed rows: row i is items[offsets[i] .. offsets[i+1]).
struct Csr {
  std::vector<int64_t> offsets;  // #rows + 1
  std::vector<int32_t> items;

  size_t rows() const { return offsets.empty() ? 0 : offsets.size() - 1; }
  std::span<const int32_t> row(size_t i) const {
    return {items.data() + offsets[i], static_cast<size_t>(offsets[i + 1] - offsets[i])};
  }
};

struct MeshTopology {
  Csr vertex_faces;                                // #V rows: faces using the vertex (ascending)
  std::vector<std::array<int32_t, 2>> edges;       // #E undirected edges, (lo, hi) vertex ids
  Csr edge_faces;                                  // #E rows: faces sharing the edge (ascending)
  std::vector<std::array<int32_t, 3>> face_edges;  // #F: edge id of each half-edge
  Csr face_faces;                                  // #F rows: faces across each edge (ascending)
  std::vector<uint8_t> boundary_vertex;            // #V: 1 if on a boundary edge

  std::vector<int32_t> boundary_edges;      // edges with exactly one face
  std::vector<int32_t> non_manifold_edges;  // edges with more than two faces
  std::vector<int32_t> inconsistent_edges;  // two faces traversing the edge in the same direction

  bool is_boundary_edge(int32_t e) const { return edge_faces.row(e).size() == 1; }
};

// Faces must index valid vertices (as WeldMesh guarantees). Deterministic for any thread count.
MeshTopology BuildTopology(const TriangleMesh& mesh);

}  // namespace deltavol::mesh
