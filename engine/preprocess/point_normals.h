// Oriented normals of scan points: robust PCA over a fixed-radius neighbourhood, oriented by the
// CAD and propagated over the neighbourhood graph (Hoppe et al. 1992: the orientation spreads along
// the pairs whose normals agree best first, a maximum spanning tree grown with Prim's method).
//
// Seeds: points whose PCA normal (their own and their orientation guide, below) lies within
// acos(seed_cos) of the CAD normal at the point's closest point (`cad_normals`, unit, or zero
// where the CAD gives no hint), or of its opposite; they take the CAD's side. Points on the CAD
// surface seed first and their orientation spreads over all they connect to; deeper seeds orient
// only what that leaves (a deep point's closest CAD face can be the far side of a thin wall). A
// point at most 3 radii below its closest CAD face, parallel to it by its own normal, where that
// face is intact all around the point's projection (points on it, centred on the projection), is
// that far side: it seeds with the on-surface points, facing away from the face (a pocket's wall
// that meets a bore's wall at a knife edge took the bore wall's side across the edge). The
// on-surface seeds are fixed (the tree's root), so only the other points pass through Prim's heap.
// A region's floor and rim are seeds; a vertical wall (normal at right angles to the CAD face it
// projects onto) takes its orientation from them through the graph. The graph joins each point to
// its nearest neighbours (at most graph_neighbours), and an edge carries the orientation only where
// it runs along both points' surfaces (not across a wall thinner than the radius). The orientation
// guides are plain PCA normals of the 3 x 3 x 3 cells (of the radius) around each point's cell. The
// robust PCA's reweighting stops once the plane no longer moves; sparse points' k nearest come from
// the grid's shells of cells (PointGrid::Nearest, within 8 radii). Last, VoteOrientation turns
// patches of non-seeds that face against the sheet around them.
//
// Shapes: points, cad_normals, cad_distance (signed distance to the CAD): #P (mesh frame, mm).
// Deterministic for any thread count.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::preprocess {

struct NormalSettings {
  double radius_mm = 0.4;  // PCA neighbourhood; at least ~5-6 noise sigmas and 2 spacings
  // Fewer points than this within the radius (a sparsely sampled wall seen at a grazing angle):
  // the knn nearest points instead, their farthest setting the point's support radius.
  uint32_t min_neighbours = 8;
  uint32_t knn = 16;
  double seed_cos = 0.9;  // |n . n_cad| above this seeds the orientation
  // Points within this of the CAD surface (the undamaged surface: set it to the damage
  // threshold) seed first; deeper ones only orient what those do not reach, with the confidence
  // |n . n_cad| exp(-depth / seed_depth_mm).
  double shallow_mm = 0.1;
  double seed_depth_mm = 1.0;
  // A point whose neighbourhood is not flat (smallest over middle eigenvalue above this) has no
  // reliable normal: an edge or corner of the scanned surface, or an outlier cluster.
  double max_flatness = 0.5;
  // Robust passes: neighbours weighted by Tukey's biweight (1 - (off / 2 robust_scale_mm)^2)^2 of
  // their distance from the plane (~exp(-(off / robust_scale_mm)^2), 0 beyond 2 scales)
  // (set the scale to a few noise sigmas; 0 passes = plain PCA).
  int robust_passes = 3;
  double robust_scale_mm = 0.06;
  // The orientation propagates over plain PCA normals of the 3 x 3 x 3 cells around a point's
  // (wider than its own neighbourhood, so they turn gradually over creases and bridge gaps), or
  // of this many nearest points where those cells hold fewer than half as many.
  uint32_t guide_knn = 48;
  // The orientation graph joins each point to at most this many of its nearest neighbours
  // (bounds its memory at 4 B per edge, whatever the radius holds).
  uint32_t graph_neighbours = 32;
};

struct OrientedNormals {
  std::vector<Vec3> normals;      // #P, unit; zero where valid[i] == 0
  std::vector<uint8_t> valid;     // #P
  std::vector<float> support_mm;  // #P: the neighbourhood radius used (radius_mm or the knn's)
  uint64_t too_few_neighbours = 0;
  uint64_t not_flat = 0;
  uint64_t unreached = 0;  // with a normal, but in no graph component holding a seed
  uint64_t seeds = 0;
};

// INVALID_ARGUMENT when the spans differ in size or the radius is not positive;
// RESOURCE_EXHAUSTED when the radius is far below the points' extent (grid limit).
StatusOr<OrientedNormals> EstimateOrientedNormals(std::span<const Vec3> points,
                                                  std::span<const Vec3> cad_normals,
                                                  std::span<const float> cad_distance,
                                                  const NormalSettings& settings);

// The last step of EstimateOrientedNormals (may_flip: every point but the seeds): a patch whose
// orientation disagrees with the sheet around it takes the sheet's side. Per pass (at most 3;
// every decision from the previous pass), a valid point with may_flip flips when more of its
// same-sheet neighbours within `radius_mm` (normals within acos(same_cos) of its own up to sign,
// offsets within plane_tol_mm / 2 of its plane, or for those facing its way within a fifth of their
// length: not across a thin wall or a knife edge, whose far side faces the other way by right) face
// the other way than its own. Returns how many points it flipped (net of passes). Shapes: points,
// may_flip, normals->normals: #P. INVALID_ARGUMENT when they differ or radius_mm <= 0.
StatusOr<uint64_t> VoteOrientation(std::span<const Vec3> points, std::span<const uint8_t> may_flip,
                                   double radius_mm, double same_cos, double plane_tol_mm,
                                   OrientedNormals* normals);

}  // namespace deltavol::preprocess
