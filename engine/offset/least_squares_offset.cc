#include "offset/least_squares_offset.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/partitioner.h>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <functional>

#include "mesh/normals.h"
#include "mesh/topology.h"
#include "spatial/closest_point_index.h"
#include "spatial/ray_caster.h"

namespace deltavol::offset {
namespace {

// Gauss-Newton steps of the one-sided fit (header); the active set settles in a few on the
// generated cases, the cap bounds the time on pathological input.
constexpr int kMaxOneSidedSteps = 30;
// Rounds of projecting the points again onto the moved surface (LeastSquaresOffset).
constexpr int kReprojections = 2;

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

// The membrane's weight per edge: 2 sqrt(3) A_e / |e|^2, A_e a third of the area of the edge's
// elements. It approximates the Dirichlet energy (integral of |grad o|^2) with positive weights,
// is 1 on equilateral elements (the uniform weight the smoothness was chosen with) and follows
// the surface rather than the tessellation: fans and slivers (the pole of a UV sphere, CAD fans)
// couple their close nodes strongly and their far ones weakly.
constexpr double kMinEdgeWeight = 1e-3;

std::vector<double> MembraneWeights(const TriangleMesh& m, const mesh::MeshTopology& topo) {
  std::vector<double> w(topo.edges.size(), 0.0);
  for (size_t f = 0; f < m.faces.size(); ++f) {
    const Tri& t = m.faces[f];
    const double third =
        (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]).norm() / 6;
    for (int k = 0; k < 3; ++k) w[topo.face_edges[f][k]] += third;
  }
  for (size_t e = 0; e < w.size(); ++e) {
    const double len2 = (m.vertices[topo.edges[e][1]] - m.vertices[topo.edges[e][0]]).squaredNorm();
    // Floored, so that no node is left without a membrane (a fan of zero-area elements).
    w[e] = std::max(kMinEdgeWeight, len2 > 0 ? 2 * std::sqrt(3.0) * w[e] / len2 : 0.0);
  }
  return w;
}

// The normal matrix's pattern (the edge graph's over the unknowns, whichever points take part)
// and where each element's and each edge's terms go in its values, so that a solve adds every
// point's 3 x 3 block in place (per element first, in parallel) instead of sorting 9 triplets
// per point: the matrix costs O(points + elements), not a sort of 9 x points.
struct NormalPattern {
  Eigen::SparseMatrix<double> A;                  // compressed, values zero
  std::vector<std::array<int64_t, 9>> face_slot;  // (i, k) -> value index, -1: a boundary node
  std::vector<std::array<int64_t, 4>> edge_slot;  // (u,u) (v,v) (u,v) (v,u), -1 where boundary

  NormalPattern(const TriangleMesh& m, const mesh::MeshTopology& topo,
                const std::vector<int32_t>& unknown, int32_t n) {
    std::vector<Eigen::Triplet<double>> t;
    for (int32_t u = 0; u < n; ++u) t.emplace_back(u, u, 0.0);
    for (const auto& e : topo.edges) {
      const int32_t u = unknown[e[0]], v = unknown[e[1]];
      if (u >= 0 && v >= 0) t.emplace_back(u, v, 0.0), t.emplace_back(v, u, 0.0);
    }
    A.resize(n, n);
    A.setFromTriplets(t.begin(), t.end());
    A.makeCompressed();
    auto slot = [&](int32_t r, int32_t c) -> int64_t {
      if (r < 0 || c < 0) return -1;
      const int* begin = A.innerIndexPtr() + A.outerIndexPtr()[c];
      const int* end = A.innerIndexPtr() + A.outerIndexPtr()[c + 1];
      return std::lower_bound(begin, end, r) - A.innerIndexPtr();
    };
    face_slot.resize(m.faces.size());
    for (size_t f = 0; f < m.faces.size(); ++f) {
      for (int i = 0; i < 3; ++i) {
        for (int k = 0; k < 3; ++k)
          face_slot[f][3 * i + k] = slot(unknown[m.faces[f][i]], unknown[m.faces[f][k]]);
      }
    }
    edge_slot.resize(topo.edges.size());
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      const int32_t u = unknown[topo.edges[e][0]], v = unknown[topo.edges[e][1]];
      edge_slot[e] = {slot(u, u), slot(v, v), slot(u, v), slot(v, u)};
    }
  }
};

// The least-squares system: points (footprints, node weights) and the membrane.
struct Fit {
  const TriangleMesh& m;
  const std::vector<Footprint>& feet;  // (updated by the re-projections)
  const std::vector<std::array<double, 3>>& weights;
  const std::vector<int32_t>& unknown;  // #V -> unknown index, -1 for boundary nodes
  const mesh::MeshTopology& topo;
  int32_t n;                               // unknowns
  double lambda;                           // membrane weight
  const std::vector<double>& edge_weight;  // per topo edge (MembraneWeights)
  const NormalPattern& pattern;

  // The model height of point j above M_segmented: sum_k a_k o_k (boundary offsets 0).
  double Height(const Eigen::VectorXd& o, size_t j) const {
    const Tri& f = m.faces[feet[j].face];
    double z = 0;
    for (int k = 0; k < 3; ++k) {
      if (unknown[f[k]] >= 0) z += weights[j][k] * o[unknown[f[k]]];
    }
    return z;
  }

  // sum_j (min(0, height_j) - d_j)^2 + lambda sum_edges (o_u - o_v)^2.
  double OneSidedObjective(const Eigen::VectorXd& o) const {
    double e = tbb::parallel_deterministic_reduce(
        tbb::blocked_range<size_t>(0, feet.size(), 4096), 0.0,
        [&](const tbb::blocked_range<size_t>& r, double acc) {
          for (size_t j = r.begin(); j < r.end(); ++j) {
            if (feet[j].face < 0) continue;
            const double d = std::min(0.0, Height(o, j)) - feet[j].height;
            acc += d * d;
          }
          return acc;
        },
        std::plus<double>(), tbb::simple_partitioner());
    for (size_t k = 0; k < topo.edges.size(); ++k) {
      const int32_t u = unknown[topo.edges[k][0]], v = unknown[topo.edges[k][1]];
      const double d = (u >= 0 ? o[u] : 0.0) - (v >= 0 ? o[v] : 0.0);
      e += lambda * edge_weight[k] * d * d;
    }
    return e;
  }

  // Normal matrix of the points with active[j] plus the membrane (NormalSystem).
  Eigen::SparseMatrix<double> NormalMatrix(const std::vector<uint8_t>& active,
                                           Eigen::VectorXd* rhs = nullptr) const;

  // Least-squares offsets over the active points (Eigen sparse Cholesky, pattern analysed).
  StatusOr<Eigen::VectorXd> Solve(
      const std::vector<uint8_t>& active,
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>>* solver) const {
    Eigen::VectorXd rhs;
    solver->factorize(NormalMatrix(active, &rhs));
    if (solver->info() != Eigen::Success) {
      return InternalError("offset: least-squares system is singular");
    }
    Eigen::VectorXd o = solver->solve(rhs);
    if (solver->info() != Eigen::Success || !o.allFinite()) {
      return InternalError("offset: least-squares solve failed");
    }
    return o;
  }
};

Eigen::SparseMatrix<double> Fit::NormalMatrix(const std::vector<uint8_t>& active,
                                              Eigen::VectorXd* rhs) const {
  // Per element: the sum over its active points of a a^T and of a d (points in index order
  // within an element, elements in parallel: the same sums on any thread count).
  const size_t nf = m.faces.size();
  std::vector<uint32_t> first(nf + 1, 0), order;
  for (size_t j = 0; j < feet.size(); ++j) {
    if (active[j]) ++first[feet[j].face + 1];
  }
  for (size_t f = 0; f < nf; ++f) first[f + 1] += first[f];
  order.resize(first[nf]);
  {
    std::vector<uint32_t> fill(first.begin(), first.end() - 1);
    for (size_t j = 0; j < feet.size(); ++j) {
      if (active[j]) order[fill[feet[j].face]++] = static_cast<uint32_t>(j);
    }
  }
  std::vector<std::array<double, 12>> block(nf);  // 9 of a a^T, 3 of a d
  tbb::parallel_for(tbb::blocked_range<size_t>(0, nf, 256), [&](const auto& r) {
    for (size_t f = r.begin(); f < r.end(); ++f) {
      std::array<double, 12> b{};
      for (uint32_t q = first[f]; q < first[f + 1]; ++q) {
        const uint32_t j = order[q];
        const auto& a = weights[j];
        for (int i = 0; i < 3; ++i) {
          for (int k = 0; k < 3; ++k) b[3 * i + k] += a[i] * a[k];
          b[9 + i] += a[i] * feet[j].height;
        }
      }
      block[f] = b;
    }
  });
  Eigen::SparseMatrix<double> A = pattern.A;
  double* value = A.valuePtr();
  if (rhs) *rhs = Eigen::VectorXd::Zero(n);
  for (size_t f = 0; f < nf; ++f) {
    if (first[f] == first[f + 1]) continue;
    for (int q = 0; q < 9; ++q) {
      if (pattern.face_slot[f][q] >= 0) value[pattern.face_slot[f][q]] += block[f][q];
    }
    if (rhs) {
      for (int i = 0; i < 3; ++i) {
        const int32_t ui = unknown[m.faces[f][i]];
        if (ui >= 0) (*rhs)[ui] += block[f][9 + i];
      }
    }
  }
  // The membrane: w (o_u - o_v)^2 with o = 0 on the boundary.
  for (size_t k = 0; k < topo.edges.size(); ++k) {
    const double w = lambda * edge_weight[k];
    const auto& sl = pattern.edge_slot[k];
    if (sl[0] >= 0) value[sl[0]] += w;
    if (sl[1] >= 0) value[sl[1]] += w;
    if (sl[2] >= 0) value[sl[2]] -= w, value[sl[3]] -= w;
  }
  return A;
}

// Per point: the weights a_k of its element's nodes in the model height sum_k a_k o_k. Along a
// common direction the height is the offset itself; along node normals, its part along the
// element normal. *used: the points on the segment.
std::vector<std::array<double, 3>> ModelWeights(const TriangleMesh& m,
                                                const std::vector<Footprint>& feet,
                                                std::span<const Vec3> normals, bool common,
                                                size_t* used) {
  const std::vector<Vec3> face_normals = mesh::FaceNormals(m);
  std::vector<std::array<double, 3>> weights(feet.size());
  *used = 0;
  for (size_t j = 0; j < feet.size(); ++j) {
    if (feet[j].face < 0) continue;
    const Tri& f = m.faces[feet[j].face];
    for (int k = 0; k < 3; ++k) {
      weights[j][k] = common ? feet[j].bary[k]
                             : feet[j].bary[k] * normals[f[k]].dot(face_normals[feet[j].face]);
    }
    ++*used;
  }
  return weights;
}

// The one-sided model (header) from the offsets *o: Gauss-Newton steps on its active set (the
// points below the fitted surface), each step halved until the objective decreases, so the
// iteration cannot cycle; at most kMaxOneSidedSteps. *steps counts them; *settled when the
// active set stopped changing or no step lowers the objective noticeably.
Status OneSidedFit(const Fit& fit, const std::vector<Footprint>& feet,
                   Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>>* solver,
                   const CancelToken* cancel, Eigen::VectorXd* o, std::vector<uint8_t>* active,
                   int* steps, bool* settled) {
  double objective = fit.OneSidedObjective(*o);
  for (int k = 0; k < kMaxOneSidedSteps; ++k, ++*steps) {
    const size_t changed = tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, feet.size(), 4096), size_t{0},
        [&](const tbb::blocked_range<size_t>& r, size_t acc) {
          for (size_t j = r.begin(); j < r.end(); ++j) {
            if (feet[j].face < 0) continue;
            const uint8_t below = fit.Height(*o, j) < 0;
            acc += below != (*active)[j];
            (*active)[j] = below;
          }
          return acc;
        },
        std::plus<size_t>());
    *settled = changed == 0;
    if (*settled) return OkStatus();
    if (cancel && cancel->cancelled()) return CancelledError("offset cancelled");
    DELTAVOL_ASSIGN_OR_RETURN(const Eigen::VectorXd target, fit.Solve(*active, solver));
    *settled = true;  // unless a step below lowers the objective noticeably
    for (double step = 1; step >= 1.0 / 64; step /= 2) {
      const Eigen::VectorXd trial = *o + step * (target - *o);
      const double value = fit.OneSidedObjective(trial);
      if (value < objective) {
        *settled = objective - value <= 1e-12 * objective;
        *o = trial;
        objective = value;
        break;
      }
    }
    if (*settled) return OkStatus();
  }
  return OkStatus();
}

// Projects the points again onto the surface moved by the offsets o (nodes at v + o n): their
// footprints, heights and weights taken there (point-to-plane, as in ICP). False when the moved
// surface cannot be indexed (degenerate): the fit so far stands.
bool Reproject(const TriangleMesh& m, std::span<const Vec3> normals,
               const std::vector<int32_t>& unknown, const Eigen::VectorXd& o,
               std::span<const Vec3> points, std::vector<Footprint>* feet,
               std::vector<std::array<double, 3>>* weights) {
  TriangleMesh moved = m;
  for (size_t v = 0; v < m.vertices.size(); ++v) {
    if (unknown[v] >= 0) moved.vertices[v] += o[unknown[v]] * normals[v];
  }
  auto index = spatial::ClosestPointIndex::Build(moved);
  if (!index.ok()) return false;
  const std::vector<spatial::ClosestPoint> hits = (*index)->QueryBatch(points);
  const std::vector<Vec3> moved_normals = mesh::FaceNormals(moved);
  for (size_t j = 0; j < feet->size(); ++j) {
    Footprint& foot = (*feet)[j];
    if (foot.face < 0 || !hits[j].found()) continue;
    const int32_t f = hits[j].face;
    foot.face = f;
    foot.bary = hits[j].bary;
    double h = 0;  // the moved surface's model height at the new footprint
    for (int k = 0; k < 3; ++k) {
      const int32_t v = m.faces[f][k];
      (*weights)[j][k] = hits[j].bary[k] * normals[v].dot(moved_normals[f]);
      if (unknown[v] >= 0) h += (*weights)[j][k] * o[unknown[v]];
    }
    foot.height = hits[j].signed_distance + h;  // above M_segmented, linearised here
  }
  return true;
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

StatusOr<OffsetResult> LeastSquaresOffset(
    const mesh::Submesh& segment, std::span<const Vec3> normals, std::span<const Vec3> points,
    const LeastSquaresSettings& s, const std::optional<Vec3>& common, const CancelToken* cancel) {
  auto cancelled = [&] { return cancel && cancel->cancelled(); };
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
  auto direction = [&](size_t v) -> const Vec3& { return common ? *common : normals[v]; };
  size_t used = 0;
  std::vector<std::array<double, 3>> weights =
      ModelWeights(m, feet, normals, common.has_value(), &used);
  const double lambda = s.smoothness * std::max(1.0, static_cast<double>(used) / n);
  const std::vector<double> edge_weight = MembraneWeights(m, topo);
  const NormalPattern pattern(m, topo, unknown, n);
  const Fit fit{m, feet, weights, unknown, topo, n, lambda, edge_weight, pattern};
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  solver.analyzePattern(fit.NormalMatrix(std::vector<uint8_t>(feet.size(), 0)));

  // Every point first; then the one-sided model (header), by Gauss-Newton steps on its active
  // set, each step halved until the objective decreases, so the iteration cannot cycle.
  std::vector<uint8_t> active(feet.size());
  for (size_t j = 0; j < feet.size(); ++j) active[j] = feet[j].face >= 0;
  if (cancelled()) return CancelledError("offset cancelled");
  DELTAVOL_ASSIGN_OR_RETURN(Eigen::VectorXd o, fit.Solve(active, &solver));
  int steps = 0;
  bool settled = false;
  auto one_sided = [&] {
    return OneSidedFit(fit, feet, &solver, cancel, &o, &active, &steps, &settled);
  };
  DELTAVOL_RETURN_IF_ERROR(one_sided());
  // Along node normals, the model height is the first-order part of the moved surface's: the
  // moved element (nodes at v + o n) is also shifted sideways by sum_k b_k o_k (n_k - (n_k .
  // N_f) N_f), which on a curved part puts the surface micrometres off the model on a dent's
  // steep wall, always deeper on a convex part (docs/accuracy.md, "Measurements behind the
  // code").
  // So the points are projected again onto the moved surface, their heights and weights taken
  // there (point-to-plane, as in ICP), and the one-sided fit resumed from the offsets so far.
  // Along a common direction the model is exact (a height field along it): no re-projection.
  for (int round = 0; !common && round < kReprojections; ++round) {
    if (cancelled()) return CancelledError("offset cancelled");
    if (!Reproject(m, normals, unknown, o, points, &feet, &weights)) break;
    DELTAVOL_RETURN_IF_ERROR(one_sided());
  }
  r.node_weight.assign(nv, 0.0);
  for (size_t j = 0; j < feet.size(); ++j) {
    if (feet[j].face < 0) continue;
    const Tri& f = m.faces[feet[j].face];
    for (int k = 0; k < 3; ++k) r.node_weight[f[k]] += feet[j].bary[k];
  }
  r.iterations = 1 + steps;
  r.converged = settled;
  for (size_t v = 0; v < nv; ++v) {
    if (unknown[v] < 0) continue;
    r.offsets[v] = o[unknown[v]];
    r.positions[v] = m.vertices[v] + r.offsets[v] * direction(v);
  }
  return r;
}

}  // namespace deltavol::offset
