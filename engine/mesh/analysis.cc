#include "mesh/analysis.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>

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

std::pair<int32_t, int32_t> OverlappingShells(const TriangleMesh& mesh, const MeshTopology& topo) {
  const Components comp = FaceComponents(mesh, topo);
  if (comp.count < 2) return {-1, -1};
  constexpr size_t kSamples = 64;
  std::vector<std::vector<int32_t>> faces(comp.count);
  for (size_t f = 0; f < mesh.faces.size(); ++f) faces[comp.face_label[f]].push_back(f);
  std::vector<Aabb> box(comp.count);
  std::vector<double> volume(comp.count, 0);
  for (int32_t c = 0; c < comp.count; ++c) {
    for (const int32_t f : faces[c]) {
      const Tri& t = mesh.faces[f];
      const Vec3 &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &d = mesh.vertices[t[2]];
      box[c].Extend(a), box[c].Extend(b), box[c].Extend(d);
      volume[c] += a.dot(b.cross(d)) / 6;
    }
  }
  auto meet = [&](int32_t a, int32_t b) {
    return (box[a].min.array() <= box[b].max.array()).all() &&
           (box[b].min.array() <= box[a].max.array()).all();
  };
  // Winding number of shell c at x: its faces' solid angles over 4 pi.
  auto winding = [&](int32_t c, const Vec3& x) {
    double sum = 0;
    for (const int32_t f : faces[c]) {
      const Tri& t = mesh.faces[f];
      sum += SolidAngle(mesh.vertices[t[0]], mesh.vertices[t[1]], mesh.vertices[t[2]], x);
    }
    return sum / (4 * 3.14159265358979323846);
  };
  for (int32_t a = 0; a < comp.count; ++a) {
    if (!(volume[a] > 0)) continue;
    const double eps = 1e-4 * box[a].diagonal();
    for (int32_t b = 0; b < comp.count; ++b) {
      if (b == a || !(volume[b] > 0) || !meet(a, b)) continue;
      // A's faces whose centres lie in B's box, strided to kSamples, each probed just inside A.
      std::vector<Vec3> probes;
      for (const int32_t f : faces[a]) {
        const Tri& t = mesh.faces[f];
        const Vec3 &p = mesh.vertices[t[0]], &q = mesh.vertices[t[1]], &r = mesh.vertices[t[2]];
        const Vec3 n = (q - p).cross(r - p);
        if (!(n.norm() > 0)) continue;
        const Vec3 c = (p + q + r) / 3 - eps * n.normalized();
        if ((c.array() >= box[b].min.array()).all() && (c.array() <= box[b].max.array()).all()) {
          probes.push_back(c);
        }
      }
      const size_t stride = std::max<size_t>(1, probes.size() / kSamples);
      for (size_t k = 0; k < probes.size(); k += stride) {
        if (winding(b, probes[k]) > 0.5) return {std::min(a, b), std::max(a, b)};
      }
    }
  }
  return {-1, -1};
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
  return DeterministicFaceSum(
             mesh,
             [&](const Tri& f) { return (v[f[0]] - c).dot((v[f[1]] - c).cross(v[f[2]] - c)); }) /
         6.0;
}

double SurfaceArea(const TriangleMesh& mesh) {
  const auto& v = mesh.vertices;
  return DeterministicFaceSum(
             mesh,
             [&](const Tri& f) { return (v[f[1]] - v[f[0]]).cross(v[f[2]] - v[f[0]]).norm(); }) /
         2.0;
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
