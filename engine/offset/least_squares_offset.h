// A better offset than Algorithm 1 (the paper's future work): the node offsets along
// the normals that best explain the points, in one sparse least-squares solve with a smoothness
// term and the boundary fixed.
//
// For a point p_j projecting onto element f of M_segmented at barycentric weights b_k, with
// signed distance d_j to the CAD surface, the offset surface passes at height
//   sum_k b_k (n_k . N_f) o_k     (n_k: node normals, N_f: the element normal, o_k: offsets)
// above it; the data term is sum_j (that - d_j)^2. The smoothness term is
//   lambda * sum over edges (u, v) of w_uv (o_u - o_v)^2,   w_uv = 2 sqrt(3) A_uv / |uv|^2
// (A_uv: a third of the area of the edge's elements; w = 1 on equilateral elements), with
// lambda = smoothness x (points per internal node): a membrane that fills nodes no point
// reaches, weak against the data where points are dense. The weights approximate the integral
// of |grad o|^2 with positive weights, so the fit follows the surface, not its tessellation
// (fans and slivers, where uniform weights lose volume: docs/accuracy.md). Boundary
// offsets are 0. Solved with
// Eigen's sparse Cholesky (SimplicialLDLT).
//
// One-sided model: damage is missing material, so where the fitted surface would lie on or above
// the CAD surface the part is the CAD surface, whatever o is there; the data term is
//   sum_j (min(0, sum_k a_k o_k) - d_j)^2,
// whose points above the fitted zero level carry no information on o. Without it, the fit of a
// dent's sharp rim overshoots above the surface outside the rim (and the cut at the surface,
// volume/delta_volume.h, would drop that overshoot, adding volume). It is solved from the plain
// fit by Gauss-Newton steps on the set of points below the surface, each step halved until the
// objective decreases (so it cannot cycle), until that set stops changing (at most 30 steps;
// OffsetResult::iterations counts the solves, converged is false if the cap was hit).
//
// Curved parts: offsets along the node normals n_k move an element sideways too (by
// sum_k b_k o_k (n_k - (n_k . N_f) N_f)), so the height model above is the moved surface's
// first-order part only; on a convex part the moved surface lies deeper than the model on a
// dent's steep wall (docs/accuracy.md, "Measurements behind the code"). After
// the fit, the points are projected again onto the moved surface (closest points through a
// BVH), their heights and weights taken there, point-to-plane as in ICP (N_f then the moved
// element's normal, d_j its signed distance plus the model height there), and the one-sided
// fit resumes from the current offsets; two such rounds.
//
// Across sharp edges (the paper's Fig. 21a limit) vertex normals fan out: on a 90-degree edge
// the top face's nodes, moved down, and the front face's, moved in, sweep the same damaged
// surface twice and the shell folds. Such a segment is offset along one common direction d
// instead (CommonOffsetDirection): every node moves along d, and each point is matched to the
// place where the line through it along d crosses M_segmented (not to its closest point), so the
// fitted surface is a height field over the segment along d and cannot fold:
//   p = x + o(x) d,   o(x) = sum_k b_k o_k at the crossing x.
#pragma once

#include <optional>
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

// normals: #V unit node directions (outward); offsets are along them. With `common_direction`
// set, every node moves along it instead and points are matched along it (above).
// CANCELLED when `cancel` fires: checked before every factorization (one takes up to ~0.1 s on
// a refined region of 20 000 nodes).
StatusOr<OffsetResult> LeastSquaresOffset(const mesh::Submesh& segment,
                                          std::span<const Vec3> normals,
                                          std::span<const Vec3> points,
                                          const LeastSquaresSettings& settings,
                                          const std::optional<Vec3>& common_direction = {},
                                          const CancelToken* cancel = nullptr);

// The direction to offset a segment along when it spans a sharp edge: the normalised
// area-weighted mean of its face normals, if two adjacent faces meet at more than
// `sharp_edge_deg` (dihedral turn between their normals) and every face sees that direction at
// less than 80 degrees (so lines along it cross the segment once). nullopt otherwise (smooth
// segments keep their vertex normals), and always for sharp_edge_deg <= 0.
std::optional<Vec3> CommonOffsetDirection(const TriangleMesh& segment, double sharp_edge_deg);

}  // namespace deltavol::offset
