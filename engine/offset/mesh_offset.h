// Iterative node offset with fixed boundary: the paper's Sec. 4.4, Eq. (4) and Algorithm 1.
//
// Each iteration projects the region's scan points onto the current offset mesh M_offset (BVH
// closest points): every element stores its projected points and their signed distances (the
// distance map; negative = below the surface). Every internal node then moves along its normal by
// the mean projected distance over its adjacent elements (Eq. 4: the sum of d_j over the points
// of the n adjacent elements divided by their count), while boundary nodes stay fixed, so
// M_offset keeps the boundary of M_segmented. Iteration stops after `max_iterations` or when the
// mean node move falls below `tolerance_mm`.
//
// Nodes none of whose elements received a point would never move; they take the mean move of
// their neighbouring nodes that did (a one-ring interpolation, not in the paper).
// Distance maps and node moves are computed in parallel (TBB) by gathering through CSR
// adjacency: no atomics, the same result for any thread count.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "mesh/submesh.h"

namespace deltavol::offset {

struct OffsetSettings {
  // kLeastSquares: least_squares_offset.h (default); kPaper: Algorithm 1 below.
  enum class Method { kLeastSquares, kPaper };
  Method method = Method::kLeastSquares;
  double smoothness = 0.01;    // least squares: membrane weight per point per node
  int max_iterations = 50;     // Algorithm 1
  double tolerance_mm = 1e-4;  // mean |node move| of an iteration below which it stops
  // Least squares: a segment with a dihedral turn above this between adjacent faces is offset
  // along one common direction (least_squares_offset.h: CommonOffsetDirection); 0 = never.
  double sharp_edge_deg = 30;
  // Least squares: nodes shallower than this many times their offset's noise go back on the
  // CAD surface (DropInsignificantNodes); 0 = keep them.
  double significance_sigmas = 2;
};

struct OffsetResult {
  std::vector<Vec3> positions;    // #V local: M_offset (boundary nodes unchanged)
  std::vector<double> offsets;    // #V signed distance moved along the normal (mm, < 0 inward)
  std::vector<uint8_t> boundary;  // #V 1 = boundary node of M_segmented
  int iterations = 0;
  double last_mean_move_mm = 0;
  bool converged = false;
  // Least squares: #V the points' weight on each node (sum of their interpolation weights, ~
  // the points in its elements shared by 3); empty for Algorithm 1.
  std::vector<double> node_weight;
};

// Noise patches: puts back on the CAD surface every connected patch of nodes below it (offset
// < 0, connected through element edges) whose deepest node is shallower than `min_depth_mm`
// (the noise floor damage is called at, e.g. the segmentation's low threshold), as the pipeline
// already does for whole regions: the fitted offsets of undamaged surface inside a segment
// scatter around 0, and the cut at the surface (volume/delta_volume.h) would keep their negative
// half. Patches are separated by nodes on or above the surface, so no patch that is kept
// changes. Returns the number of nodes put back.
size_t DropShallowPatches(const TriangleMesh& segment, double min_depth_mm, OffsetResult* offset);

// Nodes indistinguishable from the CAD surface: puts back on it every node below it by less
// than `sigmas` x its offset's noise, sigma_mm / sqrt(max(1, node_weight)) (sigma_mm: the
// scan's noise). Inside a segment, the undamaged surface around a dent's rim is fitted with
// offsets scattered around 0 and the cut at the surface keeps their negative half: a bias of
// 0.4 x their noise over that band, which this removes but for a few percent (for 2 sigmas),
// at the price of the last micrometres of depth at the rim (a net gain on held-out generated
// parts: docs/accuracy.md). Nodes whose edge to a node on the surface would be left with
// both its elements below the surface keep their offsets: top and bottom of the shell would
// meet along it (four faces on one edge). No-op without node weights (Algorithm 1). Returns
// the number of nodes put back.
size_t DropInsignificantNodes(const TriangleMesh& segment, double sigma_mm, double sigmas,
                              OffsetResult* offset);

// `normals`: #V unit offset directions (outward; e.g. the parent mesh's vertex normals).
// `points`: the region's scan points in the mesh frame.
StatusOr<OffsetResult> OffsetSegment(const mesh::Submesh& segment, std::span<const Vec3> normals,
                                     std::span<const Vec3> points, const OffsetSettings& settings,
                                     const CancelToken* cancel = nullptr);

}  // namespace deltavol::offset
