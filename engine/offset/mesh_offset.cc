#include "offset/mesh_offset.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/partitioner.h>

#include <cmath>

#include "mesh/topology.h"
#include "spatial/closest_point_index.h"

namespace deltavol::offset {
namespace {

// Points grouped by the element they project onto (counting sort; CSR rows = elements).
mesh::Csr PointsByElement(const std::vector<spatial::ClosestPoint>& hits, size_t faces) {
  mesh::Csr csr;
  csr.offsets.assign(faces + 1, 0);
  for (const auto& h : hits) {
    if (h.found()) ++csr.offsets[h.face + 1];
  }
  for (size_t f = 0; f < faces; ++f) csr.offsets[f + 1] += csr.offsets[f];
  csr.items.resize(csr.offsets.back());
  std::vector<int64_t> fill(csr.offsets.begin(), csr.offsets.end() - 1);
  for (size_t i = 0; i < hits.size(); ++i) {
    if (hits[i].found()) csr.items[fill[hits[i].face]++] = static_cast<int32_t>(i);
  }
  return csr;
}

// One iteration's node moves (Eq. 4): the mean projected distance of the points on each node's
// adjacent elements (`hits`, against the current M_offset); internal nodes without data take the
// mean move of their one-ring nodes that have data; boundary nodes stay.
std::vector<double> NodeMoves(const TriangleMesh& m0, const mesh::MeshTopology& topo,
                              const std::vector<uint8_t>& boundary,
                              const std::vector<spatial::ClosestPoint>& hits) {
  const size_t nv = m0.vertices.size(), nf = m0.faces.size();
  std::vector<double> face_sum(nf), move(nv);
  std::vector<uint32_t> face_count(nf);
  std::vector<uint8_t> has_data(nv);
  const mesh::Csr by_face = PointsByElement(hits, nf);
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    double sum = 0;
    for (int32_t i : by_face.row(f)) sum += hits[i].signed_distance;
    face_sum[f] = sum;
    face_count[f] = static_cast<uint32_t>(by_face.row(f).size());
  });
  tbb::parallel_for(size_t(0), nv, [&](size_t v) {
    double sum = 0;
    uint64_t n = 0;
    for (int32_t f : topo.vertex_faces.row(v)) {
      sum += face_sum[f];
      n += face_count[f];
    }
    has_data[v] = n > 0 && !boundary[v];
    move[v] = has_data[v] ? sum / static_cast<double>(n) : 0.0;
  });
  std::vector<double> filled = move;
  tbb::parallel_for(size_t(0), nv, [&](size_t v) {
    if (boundary[v] || has_data[v]) return;
    double sum = 0;
    int n = 0;
    for (int32_t f : topo.vertex_faces.row(v)) {
      for (int k = 0; k < 3; ++k) {
        const int32_t u = m0.faces[f][k];
        if (has_data[u]) {
          sum += move[u];
          ++n;
        }
      }
    }
    filled[v] = n > 0 ? sum / n : 0.0;
  });
  return filled;
}

}  // namespace

StatusOr<OffsetResult> OffsetSegment(const mesh::Submesh& segment, std::span<const Vec3> normals,
                                     std::span<const Vec3> points, const OffsetSettings& s,
                                     const CancelToken* cancel) {
  const TriangleMesh& m0 = segment.mesh;
  const size_t nv = m0.vertices.size(), nf = m0.faces.size();
  if (nf == 0) return InvalidArgumentError("offset: empty segment");
  if (normals.size() != nv) return InvalidArgumentError("offset: one normal per node needed");
  if (s.max_iterations < 1) return InvalidArgumentError("offset max_iterations must be >= 1");
  if (!(s.tolerance_mm >= 0)) return InvalidArgumentError("offset tolerance_mm must be >= 0");

  const mesh::MeshTopology topo = mesh::BuildTopology(m0);
  OffsetResult r;
  r.positions = m0.vertices;
  r.offsets.assign(nv, 0);
  r.boundary = topo.boundary_vertex;
  size_t interior = 0;
  for (uint8_t b : r.boundary) interior += b == 0;
  if (interior == 0) return r;  // nothing can move (e.g. a single CAD triangle)

  for (int it = 0; it < s.max_iterations; ++it) {
    if (cancel && cancel->cancelled()) return CancelledError("offset cancelled");
    // Distance map of the current M_offset (Sec. 4.4, Fig. 12a / 13a).
    TriangleMesh current{r.positions, m0.faces};
    DELTAVOL_ASSIGN_OR_RETURN(auto index, spatial::ClosestPointIndex::Build(std::move(current)));
    const std::vector<double> filled = NodeMoves(m0, topo, r.boundary, index->QueryBatch(points));
    const double total = tbb::parallel_deterministic_reduce(
        tbb::blocked_range<size_t>(0, nv, 1024), 0.0,
        [&](const tbb::blocked_range<size_t>& b, double acc) {
          for (size_t v = b.begin(); v != b.end(); ++v) {
            if (r.boundary[v]) continue;
            r.offsets[v] += filled[v];
            r.positions[v] = m0.vertices[v] + r.offsets[v] * normals[v];
            acc += std::abs(filled[v]);
          }
          return acc;
        },
        [](double a, double b) { return a + b; }, tbb::simple_partitioner());
    r.iterations = it + 1;
    r.last_mean_move_mm = total / static_cast<double>(interior);
    if (r.last_mean_move_mm < s.tolerance_mm) {
      r.converged = true;
      break;
    }
  }
  return r;
}

size_t DropShallowPatches(const TriangleMesh& m, double min_depth_mm, OffsetResult* off) {
  const size_t nv = off->offsets.size();
  if (!(min_depth_mm > 0) || nv != m.vertices.size()) return 0;
  const mesh::MeshTopology topo = mesh::BuildTopology(m);
  std::vector<std::vector<int32_t>> next(nv);  // edge neighbours
  for (const auto& e : topo.edges) {
    next[e[0]].push_back(e[1]);
    next[e[1]].push_back(e[0]);
  }
  std::vector<uint8_t> seen(nv, 0);
  std::vector<int32_t> stack, patch;
  size_t dropped = 0;
  for (size_t v0 = 0; v0 < nv; ++v0) {
    if (seen[v0] || !(off->offsets[v0] < 0)) continue;
    seen[v0] = 1;
    stack.assign(1, static_cast<int32_t>(v0));
    patch.clear();
    double deepest = 0;
    while (!stack.empty()) {
      const int32_t v = stack.back();
      stack.pop_back();
      patch.push_back(v);
      deepest = std::min(deepest, off->offsets[v]);
      for (int32_t u : next[v]) {
        if (!seen[u] && off->offsets[u] < 0) {
          seen[u] = 1;
          stack.push_back(u);
        }
      }
    }
    if (deepest > -min_depth_mm) {
      for (int32_t v : patch) {
        off->offsets[v] = 0;
        off->positions[v] = m.vertices[v];
      }
      dropped += patch.size();
    }
  }
  return dropped;
}

size_t DropInsignificantNodes(const TriangleMesh& m, double sigma_mm, double sigmas,
                              OffsetResult* off) {
  const size_t nv = off->offsets.size();
  if (!(sigma_mm > 0) || !(sigmas > 0) || off->node_weight.size() != nv ||
      m.vertices.size() != nv || off->boundary.size() != nv) {
    return 0;
  }
  std::vector<uint8_t> drop(nv, 0);
  for (size_t v = 0; v < nv; ++v) {
    const double noise = sigma_mm / std::sqrt(std::max(1.0, off->node_weight[v]));
    drop[v] = off->offsets[v] < 0 && off->offsets[v] > -sigmas * noise;
  }
  // An interior edge whose two nodes end on the surface while both its elements keep a node
  // below it would be shared by four faces of the shell (top and bottom meet along it): such
  // an edge's dropped nodes keep their offsets, until no such edge is left.
  const mesh::MeshTopology topo = mesh::BuildTopology(m);
  auto below = [&](int32_t v) { return off->offsets[v] < 0 && !drop[v] && !off->boundary[v]; };
  auto on_surface = [&](int32_t v) { return drop[v] || off->boundary[v] || off->offsets[v] == 0; };
  for (bool again = true; again;) {
    again = false;
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      const auto [a, b] = topo.edges[e];
      if ((!drop[a] && !drop[b]) || !on_surface(a) || !on_surface(b)) continue;
      const auto faces = topo.edge_faces.row(static_cast<int32_t>(e));
      if (faces.size() != 2) continue;
      bool pinched = true;
      for (int32_t f : faces) {
        bool any = false;
        for (int32_t v : m.faces[f]) any |= below(v);
        pinched &= any;
      }
      if (!pinched) continue;
      drop[a] = drop[b] = 0;
      again = true;
    }
  }
  size_t dropped = 0;
  for (size_t v = 0; v < nv; ++v) {
    if (!drop[v]) continue;
    off->positions[v] = m.vertices[v];
    off->offsets[v] = 0;
    ++dropped;
  }
  return dropped;
}

}  // namespace deltavol::offset
