#include "offset/least_squares_offset.h"

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include "mesh/normals.h"
#include "mesh/topology.h"
#include "spatial/closest_point_index.h"

namespace deltavol::offset {

StatusOr<OffsetResult> LeastSquaresOffset(const mesh::Submesh& segment,
                                          std::span<const Vec3> normals,
                                          std::span<const Vec3> points,
                                          const LeastSquaresSettings& s) {
  const TriangleMesh& m = segment.mesh;
  const size_t nv = m.vertices.size();
  if (m.faces.empty()) return InvalidArgumentError("offset: empty segment");
  if (normals.size() != nv) return InvalidArgumentError("offset: one normal per node needed");
  if (!(s.smoothness > 0)) return InvalidArgumentError("offset smoothness must be > 0");
  const mesh::MeshTopology topo = mesh::BuildTopology(m);
  OffsetResult r;
  r.positions = m.vertices;
  r.offsets.assign(nv, 0);
  r.boundary = topo.boundary_vertex;
  std::vector<int32_t> unknown(nv, -1);
  int32_t n = 0;
  for (size_t v = 0; v < nv; ++v) {
    if (!r.boundary[v]) unknown[v] = n++;
  }
  if (n == 0) return r;

  DELTAVOL_ASSIGN_OR_RETURN(auto index, spatial::ClosestPointIndex::Build(m));
  const auto hits = index->QueryBatch(points);
  const std::vector<Vec3> face_normals = mesh::FaceNormals(m);
  std::vector<Eigen::Triplet<double>> t;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n);
  size_t used = 0;
  for (const auto& h : hits) {
    if (!h.found()) continue;
    const Tri& f = m.faces[h.face];
    double a[3];
    for (int k = 0; k < 3; ++k) a[k] = h.bary[k] * normals[f[k]].dot(face_normals[h.face]);
    for (int i = 0; i < 3; ++i) {
      const int32_t ui = unknown[f[i]];
      if (ui < 0) continue;
      rhs[ui] += a[i] * h.signed_distance;
      for (int j = 0; j < 3; ++j) {
        const int32_t uj = unknown[f[j]];
        if (uj >= 0) t.emplace_back(ui, uj, a[i] * a[j]);
      }
    }
    ++used;
  }
  const double lambda = s.smoothness * std::max(1.0, static_cast<double>(used) / n);
  for (const auto& e : topo.edges) {
    const int32_t u = unknown[e[0]], v = unknown[e[1]];
    // (o_u - o_v)^2 with o = 0 on the boundary.
    if (u >= 0) t.emplace_back(u, u, lambda);
    if (v >= 0) t.emplace_back(v, v, lambda);
    if (u >= 0 && v >= 0) {
      t.emplace_back(u, v, -lambda);
      t.emplace_back(v, u, -lambda);
    }
  }
  Eigen::SparseMatrix<double> A(n, n);
  A.setFromTriplets(t.begin(), t.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
  if (solver.info() != Eigen::Success) return InternalError("offset: least-squares system is singular");
  const Eigen::VectorXd o = solver.solve(rhs);
  if (solver.info() != Eigen::Success || !o.allFinite()) {
    return InternalError("offset: least-squares solve failed");
  }
  for (size_t v = 0; v < nv; ++v) {
    if (unknown[v] < 0) continue;
    r.offsets[v] = o[unknown[v]];
    r.positions[v] = m.vertices[v] + r.offsets[v] * normals[v];
  }
  r.iterations = 1;
  r.converged = true;
  return r;
}

}  // namespace deltavol::offset
