// A better offset than Algorithm 1 (the paper's future work; issue 5): the node offsets along
// the normals that best explain the points, in one sparse least-squares solve with a smoothness
// term and the boundary fixed.
//
// For a point p_j projecting onto element f of M_segmented at barycentric weights b_k, with
// signed distance d_j to the CAD surface, the offset surface passes at height
//   sum_k b_k (n_k . N_f) o_k     (n_k: node normals, N_f: the element normal, o_k: offsets)
// above it; the data term is sum_j (that - d_j)^2. The smoothness term is
//   lambda * sum over internal edges (u, v) of (o_u - o_v)^2,
// with lambda = smoothness x (points per internal node): a membrane that fills nodes no point
// reaches, weak against the data where points are dense. Boundary offsets are 0. Solved with
// Eigen's sparse Cholesky (SimplicialLDLT).
#pragma once

#include <span>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "mesh/submesh.h"
#include "offset/mesh_offset.h"

namespace deltavol::offset {

struct LeastSquaresSettings {
  double smoothness = 0.01;  // measured on generated parts: docs/accuracy.md
};

StatusOr<OffsetResult> LeastSquaresOffset(const mesh::Submesh& segment,
                                          std::span<const Vec3> normals,
                                          std::span<const Vec3> points,
                                          const LeastSquaresSettings& settings);

}  // namespace deltavol::offset
