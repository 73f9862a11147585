#include "mesh/topology.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_scan.h>
#include <tbb/parallel_sort.h>

#include <numeric>

namespace deltavol::mesh {
namespace {

// Row offsets of a CSR whose rows are the runs of equal `row_of(i)` in a sorted sequence of n
// items, for `rows` rows (rows with no item are empty). Parallel; no atomics.
template <typename RowOf>
std::vector<int64_t> OffsetsFromSorted(size_t n, size_t rows, RowOf row_of) {
  std::vector<int64_t> offsets(rows + 1, 0);
  if (n == 0) return offsets;
  // Item i starts its row r = row_of(i) if i == 0 or the previous item's row differs; it then
  // also fills offsets of the empty rows between the two.
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
    for (size_t i = r.begin(); i != r.end(); ++i) {
      const int64_t cur = row_of(i);
      const int64_t prev = i == 0 ? -1 : row_of(i - 1);
      for (int64_t k = prev + 1; k <= cur; ++k) offsets[k] = static_cast<int64_t>(i);
    }
  });
  for (int64_t k = row_of(n - 1) + 1; k <= static_cast<int64_t>(rows); ++k) offsets[k] = n;
  return offsets;
}

// Undirected edges as (lo, hi, half-edge) triples, sorted.
struct HalfEdge {
  uint64_t key;  // lo << 32 | hi
  uint64_t he;   // 3 * face + corner
  bool operator<(const HalfEdge& o) const { return key != o.key ? key < o.key : he < o.he; }
};

// vertex -> faces: sort (vertex << 32 | face) keys.
void VertexFaces(const TriangleMesh& mesh, MeshTopology* topo) {
  MeshTopology& t = *topo;
  const size_t nf = mesh.faces.size(), nv = mesh.vertices.size();
  std::vector<uint64_t> keys(3 * nf);
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    for (int k = 0; k < 3; ++k) {
      keys[3 * f + k] = (static_cast<uint64_t>(mesh.faces[f][k]) << 32) | f;
    }
  });
  tbb::parallel_sort(keys.begin(), keys.end());
  t.vertex_faces.offsets =
      OffsetsFromSorted(keys.size(), nv, [&](size_t i) { return int64_t(keys[i] >> 32); });
  t.vertex_faces.items.resize(keys.size());
  tbb::parallel_for(size_t(0), keys.size(), [&](size_t i) {
    t.vertex_faces.items[i] = static_cast<int32_t>(keys[i] & 0xffffffffu);
  });
}

std::vector<HalfEdge> SortedHalfEdges(const TriangleMesh& mesh) {
  const size_t nf = mesh.faces.size();
  std::vector<HalfEdge> hes(3 * nf);
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    for (int k = 0; k < 3; ++k) {
      const uint64_t a = static_cast<uint32_t>(mesh.faces[f][k]);
      const uint64_t b = static_cast<uint32_t>(mesh.faces[f][(k + 1) % 3]);
      hes[3 * f + k] = {a < b ? (a << 32 | b) : (b << 32 | a), 3 * f + k};
    }
  });
  tbb::parallel_sort(hes.begin(), hes.end());
  return hes;
}

// The edges, each face's edges and each edge's faces, from the sorted half-edges.
void Edges(const std::vector<HalfEdge>& hes, size_t nf, MeshTopology* topo) {
  MeshTopology& t = *topo;
  // Edge id of each sorted half-edge: exclusive count of run starts (parallel scan).
  std::vector<int32_t> edge_of(hes.size());
  const int32_t ne = tbb::parallel_scan(
      tbb::blocked_range<size_t>(0, hes.size(), 1 << 14), int32_t(0),
      [&](const tbb::blocked_range<size_t>& r, int32_t sum, bool final) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
          if (i == 0 || hes[i].key != hes[i - 1].key) ++sum;
          if (final) edge_of[i] = sum - 1;
        }
        return sum;
      },
      [](int32_t a, int32_t b) { return a + b; });
  t.edges.resize(ne);
  t.face_edges.resize(nf);
  t.edge_faces.items.resize(hes.size());
  t.edge_faces.offsets =
      OffsetsFromSorted(hes.size(), ne, [&](size_t i) { return int64_t(edge_of[i]); });
  tbb::parallel_for(size_t(0), hes.size(), [&](size_t i) {
    const int32_t e = edge_of[i];
    const uint64_t f = hes[i].he / 3;
    t.edges[e] = {static_cast<int32_t>(hes[i].key >> 32),
                  static_cast<int32_t>(hes[i].key & 0xffffffffu)};
    t.face_edges[f][hes[i].he % 3] = e;
    t.edge_faces.items[i] = static_cast<int32_t>(f);
  });
}

// Boundary, non-manifold and inconsistently oriented edges; boundary vertices.
void ClassifyEdges(const TriangleMesh& mesh, const std::vector<HalfEdge>& hes, MeshTopology* topo) {
  MeshTopology& t = *topo;
  const int32_t ne = static_cast<int32_t>(t.edges.size());
  t.boundary_vertex.assign(mesh.vertices.size(), 0);
  for (int32_t e = 0; e < ne; ++e) {
    const auto row = t.edge_faces.row(e);
    if (row.size() == 1) {
      t.boundary_edges.push_back(e);
      t.boundary_vertex[t.edges[e][0]] = t.boundary_vertex[t.edges[e][1]] = 1;
    } else if (row.size() > 2) {
      t.non_manifold_edges.push_back(e);
    } else {
      // Both half-edges: same direction means inconsistent orientation.
      const int64_t base = t.edge_faces.offsets[e];
      const HalfEdge& h0 = hes[base];
      const HalfEdge& h1 = hes[base + 1];
      const int32_t from0 = mesh.faces[h0.he / 3][h0.he % 3];
      const int32_t from1 = mesh.faces[h1.he / 3][h1.he % 3];
      if (from0 == from1) t.inconsistent_edges.push_back(e);
    }
  }
}

// face -> faces across its edges (two passes: count, then fill), each row sorted.
void FaceFaces(size_t nf, MeshTopology* topo) {
  MeshTopology& t = *topo;
  std::vector<int64_t> counts(nf + 1, 0);
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    int64_t c = 0;
    for (int k = 0; k < 3; ++k)
      c += static_cast<int64_t>(t.edge_faces.row(t.face_edges[f][k]).size()) - 1;
    counts[f + 1] = c;
  });
  std::partial_sum(counts.begin(), counts.end(), counts.begin());
  t.face_faces.offsets = std::move(counts);
  t.face_faces.items.resize(t.face_faces.offsets.back());
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    int64_t w = t.face_faces.offsets[f];
    for (int k = 0; k < 3; ++k) {
      for (int32_t g : t.edge_faces.row(t.face_edges[f][k])) {
        if (g != static_cast<int32_t>(f)) t.face_faces.items[w++] = g;
      }
    }
    std::sort(t.face_faces.items.begin() + t.face_faces.offsets[f], t.face_faces.items.begin() + w);
  });
}

}  // namespace

MeshTopology BuildTopology(const TriangleMesh& mesh) {
  MeshTopology t;
  VertexFaces(mesh, &t);
  const std::vector<HalfEdge> hes = SortedHalfEdges(mesh);
  Edges(hes, mesh.faces.size(), &t);
  ClassifyEdges(mesh, hes, &t);
  FaceFaces(mesh.faces.size(), &t);
  return t;
}

}  // namespace deltavol::mesh
