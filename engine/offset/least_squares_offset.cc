#include "offset/least_squares_offset.h"

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include "mesh/normals.h"
#include "mesh/topology.h"
#include "spatial/closest_point_index.h"
#include "spatial/ray_caster.h"

namespace deltavol::offset {
namespace {

// Where a point sits over M_segmented: face (-1: nowhere), barycentrics, signed height (mm).
struct Footprint {
  int32_t face = -1;
  Vec3 bary = Vec3::Zero();
  double height = 0;
};

// Closest points (signed distance along the pseudo-normal).
StatusOr<std::vector<Footprint>> ClosestFootprints(const TriangleMesh& m,
                                                   std::span<const Vec3> points) {
  DELTAVOL_ASSIGN_OR_RETURN(auto index, spatial::ClosestPointIndex::Build(m));
  const auto hits = index->QueryBatch(points);
  std::vector<Footprint> out(hits.size());
  for (size_t i = 0; i < hits.size(); ++i) {
    if (!hits[i].found()) continue;
    out[i] = {hits[i].face, hits[i].bary, hits[i].signed_distance};
  }
  return out;
}

// Crossings of the lines p + s d with M_segmented: the crossing nearest to p (height s < 0 below
// the surface). Points whose line misses the segment get no footprint.
StatusOr<std::vector<Footprint>> FootprintsAlong(const TriangleMesh& m,
                                                 std::span<const Vec3> points, const Vec3& d) {
  DELTAVOL_ASSIGN_OR_RETURN(auto caster, spatial::RayCaster::Build(m));
  const Aabb box = ComputeAabb(m.vertices);
  const double reach = 2 * (box.max - box.min).norm() + 1;
  std::vector<Footprint> out(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    const Vec3 origin = points[i] - reach * d;
    double best = std::numeric_limits<double>::infinity();
    for (const spatial::RayHit& h : caster->AllHits(origin, d, 2 * reach)) {
      if (std::abs(h.t - reach) >= std::abs(best - reach)) continue;
      best = h.t;
      out[i].face = h.face;
    }
    if (out[i].face < 0) continue;
    const Tri& f = m.faces[out[i].face];
    const Vec3 x = origin + best * d;
    const Vec3 a = m.vertices[f[0]], b = m.vertices[f[1]], c = m.vertices[f[2]];
    const Vec3 n = (b - a).cross(c - a);
    const double area2 = n.squaredNorm();
    if (!(area2 > 0)) {
      out[i].face = -1;
      continue;
    }
    const double wb = (x - a).cross(c - a).dot(n) / area2, wc = (b - a).cross(x - a).dot(n) / area2;
    out[i].bary = Vec3(1 - wb - wc, wb, wc);
    out[i].height = reach - best;  // p = x + height * d
  }
  return out;
}

}  // namespace

std::optional<Vec3> CommonOffsetDirection(const TriangleMesh& m, double sharp_edge_deg) {
  if (!(sharp_edge_deg > 0) || m.faces.empty()) return std::nullopt;
  const std::vector<Vec3> fn = mesh::FaceNormals(m);
  const mesh::MeshTopology topo = mesh::BuildTopology(m);
  const double cos_sharp = std::cos(sharp_edge_deg * M_PI / 180);
  bool sharp = false;
  for (size_t e = 0; e < topo.edges.size() && !sharp; ++e) {
    const auto faces = topo.edge_faces.row(static_cast<int32_t>(e));
    if (faces.size() == 2 && fn[faces[0]].dot(fn[faces[1]]) < cos_sharp) sharp = true;
  }
  if (!sharp) return std::nullopt;
  Vec3 mean = Vec3::Zero();
  for (size_t f = 0; f < m.faces.size(); ++f) {
    const Tri& t = m.faces[f];
    mean += (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
  }
  if (!(mean.norm() > 0)) return std::nullopt;
  const Vec3 d = mean.normalized();
  const double cos_view = std::cos(80 * M_PI / 180);
  for (const Vec3& n : fn) {
    if (n.dot(d) < cos_view) return std::nullopt;  // a face would be crossed edge-on or twice
  }
  return d;
}


StatusOr<OffsetResult> LeastSquaresOffset(const mesh::Submesh& segment,
                                          std::span<const Vec3> normals,
                                          std::span<const Vec3> points,
                                          const LeastSquaresSettings& s,
                                          const std::optional<Vec3>& common) {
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

  // Each point's footprint on M_segmented (face, barycentrics) and its height above it.
  std::vector<Footprint> feet;
  if (common) {
    DELTAVOL_ASSIGN_OR_RETURN(feet, FootprintsAlong(m, points, *common));
  } else {
    DELTAVOL_ASSIGN_OR_RETURN(feet, ClosestFootprints(m, points));
  }
  const std::vector<Vec3> face_normals = mesh::FaceNormals(m);
  auto direction = [&](size_t v) -> const Vec3& { return common ? *common : normals[v]; };
  std::vector<Eigen::Triplet<double>> t;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n);
  size_t used = 0;
  for (const Footprint& h : feet) {
    if (h.face < 0) continue;
    const Tri& f = m.faces[h.face];
    double a[3];
    // Along a common direction the height is the offset itself; along node normals, its part
    // along the element normal.
    for (int k = 0; k < 3; ++k) {
      a[k] = common ? h.bary[k] : h.bary[k] * normals[f[k]].dot(face_normals[h.face]);
    }
    for (int i = 0; i < 3; ++i) {
      const int32_t ui = unknown[f[i]];
      if (ui < 0) continue;
      rhs[ui] += a[i] * h.height;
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
    r.positions[v] = m.vertices[v] + r.offsets[v] * direction(v);
  }
  r.iterations = 1;
  r.converged = true;
  return r;
}

}  // namespace deltavol::offset
