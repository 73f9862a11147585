#include "mesh/analysis.h"

#include <algorithm>
#include <atomic>
#include <numeric>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>
#include <tbb/partitioner.h>

#include "common/union_find.h"

namespace deltavol::mesh {
namespace {

// Sum of per-face terms with a fixed split (simple_partitioner + grain size), so the rounding
// and hence the result do not depend on the number of threads.
template <typename Term>
double DeterministicFaceSum(const TriangleMesh& mesh, Term term) {
  return tbb::parallel_deterministic_reduce(
      tbb::blocked_range<size_t>(0, mesh.faces.size(), 4096), 0.0,
      [&](const tbb::blocked_range<size_t>& r, double s) {
        for (size_t f = r.begin(); f != r.end(); ++f) s += term(mesh.faces[f]);
        return s;
      },
      [](double a, double b) { return a + b; }, tbb::simple_partitioner());
}

}  // namespace

Components FaceComponents(const TriangleMesh& mesh, const MeshTopology& topo) {
  const size_t nf = mesh.faces.size();
  UnionFind<int32_t> sets(nf);  // the root is always the lowest face id
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    const auto row = topo.edge_faces.row(e);
    for (size_t k = 1; k < row.size(); ++k) sets.Union(row[0], row[k]);
  }
  Components c;
  c.face_label.assign(nf, -1);
  std::vector<int32_t> label_of_root(nf, -1);
  for (size_t f = 0; f < nf; ++f) {
    const int32_t r = sets.Find(static_cast<int32_t>(f));
    if (label_of_root[r] < 0) label_of_root[r] = c.count++;
    c.face_label[f] = label_of_root[r];
  }
  return c;
}

std::string WatertightDefects(const MeshTopology& topo) {
  return std::to_string(topo.boundary_edges.size()) + " boundary, " +
         std::to_string(topo.non_manifold_edges.size()) + " non-manifold and " +
         std::to_string(topo.inconsistent_edges.size()) + " inconsistently oriented edges";
}

bool IsWatertight(const MeshTopology& topo) {
  return !topo.edges.empty() && topo.boundary_edges.empty() && topo.non_manifold_edges.empty() &&
         topo.inconsistent_edges.empty();
}

bool IsWatertight(const TriangleMesh& mesh) {
  if (mesh.faces.empty()) return false;
  // Each half-edge as its undirected edge (lo, hi) and its direction bit, sorted: a closed,
  // consistently oriented mesh lists every edge exactly twice, once each way.
  std::vector<uint64_t> half(3 * mesh.faces.size());
  std::atomic<bool> ok{true};
  tbb::parallel_for(tbb::blocked_range<size_t>(0, mesh.faces.size(), 4096), [&](const auto& r) {
    for (size_t f = r.begin(); f < r.end(); ++f) {
      for (int k = 0; k < 3; ++k) {
        const auto a = static_cast<uint64_t>(static_cast<uint32_t>(mesh.faces[f][k]));
        const auto b = static_cast<uint64_t>(static_cast<uint32_t>(mesh.faces[f][(k + 1) % 3]));
        if (a == b) ok.store(false, std::memory_order_relaxed);
        half[3 * f + k] = (std::min(a, b) << 32 | std::max(a, b)) << 1 | (a > b ? 1 : 0);
      }
    }
  });
  if (!ok || half.size() % 2 != 0) return false;
  tbb::parallel_sort(half.begin(), half.end());
  tbb::parallel_for(tbb::blocked_range<size_t>(0, half.size() / 2, 8192), [&](const auto& r) {
    for (size_t p = r.begin(); p < r.end(); ++p) {
      const size_t i = 2 * p;
      const bool pair =
          (half[i] >> 1) == (half[i + 1] >> 1) && (half[i] & 1) == 0 && (half[i + 1] & 1) == 1;
      const bool alone = i + 2 >= half.size() || (half[i + 2] >> 1) != (half[i] >> 1);
      if (!pair || !alone) ok.store(false, std::memory_order_relaxed);
    }
  });
  return ok;
}

double SignedVolume(const TriangleMesh& mesh) {
  if (mesh.vertices.empty()) return 0;
  // Tetrahedra against a vertex of the mesh instead of the origin: same value for a closed mesh,
  // without the cancellation a far-away origin causes.
  const auto& v = mesh.vertices;
  const Vec3 c = v[0];
  return DeterministicFaceSum(mesh, [&](const Tri& f) {
           return (v[f[0]] - c).dot((v[f[1]] - c).cross(v[f[2]] - c));
         }) / 6.0;
}

double SurfaceArea(const TriangleMesh& mesh) {
  const auto& v = mesh.vertices;
  return DeterministicFaceSum(mesh, [&](const Tri& f) {
           return (v[f[1]] - v[f[0]]).cross(v[f[2]] - v[f[0]]).norm();
         }) / 2.0;
}

}  // namespace deltavol::mesh

namespace deltavol::mesh {

MeshSummary Summarize(const TriangleMesh& mesh, const MeshTopology& topo) {
  MeshSummary s;
  s.vertices = mesh.vertices.size();
  s.faces = mesh.faces.size();
  s.edges = topo.edges.size();
  s.bbox = ComputeAabb(mesh.vertices);
  s.components = FaceComponents(mesh, topo).count;
  s.boundary_edges = topo.boundary_edges.size();
  for (uint8_t b : topo.boundary_vertex) s.boundary_vertices += b;
  s.non_manifold_edges = topo.non_manifold_edges.size();
  s.inconsistent_edges = topo.inconsistent_edges.size();
  s.watertight = IsWatertight(topo);
  s.signed_volume_mm3 = SignedVolume(mesh);
  s.area_mm2 = SurfaceArea(mesh);
  return s;
}

UnitsGuess GuessUnits(double d) {
  if (d <= 0) return {"unknown", "the mesh has no extent"};
  if (d < 1.0) {
    return {"m", "under 1 unit across: metres, or a normalised mesh; deltavol expects mm"};
  }
  if (d < 20.0) {
    return {"inch or mm", "1 to 20 units across: a small part in mm, or a part in inches"};
  }
  if (d <= 5000.0) return {"mm", "20 to 5000 units across: a part in mm"};
  return {"um", "over 5000 units across: micrometres, or a part over 5 m in mm"};
}

}  // namespace deltavol::mesh
