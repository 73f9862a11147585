// Damaged points (paper Sec. 4.2, Eqs. 2-3) and the mesh segments under them (Sec. 4.3).
//
// Each registered scan point (mesh frame) is projected onto the mesh through the BVH. A point
// below the CAD surface by more than the thresholds (hysteresis, see DamageSettings) is damaged.
// The faces receiving a damaged point's projection form M_segmented; its edge-connected
// components are the damage regions. Holes in a region (faces without projections, enclosed by it)
// are filled, so a sparse scan does not pin nodes inside the dent to the CAD surface. With
// `dilate`, each region also takes the ring of faces around it (the shallow rim below the
// threshold) and the faces around "pinch" edges (both nodes on the boundary), so that every shell
// is a manifold. Regions with fewer than `min_region_points` damaged points are not dropped
// silently: they are returned as ignored.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "spatial/closest_point_index.h"

namespace deltavol::segmentation {

struct DamageSettings {
  // Damage threshold below the CAD surface (mm), with hysteresis: faces receiving a point deeper
  // than the high threshold seed a region, which grows over adjacent faces receiving a point
  // deeper than the low one (so a dent's shallow rim is kept and isolated noisy points are not).
  // threshold_mm > 0 sets high = threshold_mm and low = low_fraction x high (the paper used one
  // fixed threshold, 1 mm on its ball valve). threshold_mm = 0 (default) derives both from the
  // scan's noise: sigma = 1.4826 x median |signed distance| of all registered points (robust:
  // the damage is a minority), high = high_sigmas x sigma, low = low_sigmas x sigma, never below
  // min_threshold_mm.
  double threshold_mm = 0;
  double low_fraction = 0.5;
  double high_sigmas = 6;
  double low_sigmas = 3;
  double min_threshold_mm = 0.01;
  // The paper's bounding-box expansion coefficient alpha (Fig. 9): a damaged point counts only if
  // it lies inside the box of its closest triangle grown by alpha times the box's largest side in
  // every direction. 0 disables the test (the BVH query already finds the right triangle).
  double alpha = 0;
  // Regions with fewer damaged points are reported as ignored (noise, stray outliers).
  uint64_t min_region_points = 10;
  bool fill_holes = true;
  bool dilate = true;
  // Hysteresis on the points before the faces': the points below the low threshold form
  // clusters (points at most cluster_spacings x the scan's spacing apart, Segment's spacing_mm),
  // and only a cluster holding at least min_region_points points below the high threshold, or
  // one point below twice the high threshold, is damage. A scanner's noise runs along its rays, so
  // where it meets the surface head-on it dips below the thresholds one point in a few hundred
  // (low) to tens of thousands (high), far apart: without this, such dips seed regions and, on a
  // fine mesh, join nearly every face into one. A cluster with a point deeper than 2 x high is
  // damage too (no noise dip gets that deep): the sparse points of a steep wall seen at a grazing
  // angle. 10 spacings bridge such walls (at 3, without the depth rule, a drafted pocket's walls
  // fell apart), and noise dips stay apart (on a fine 1.5 mm box mesh the dropped count was the
  // same from 3 to 10). The pipeline uses the same clusters for the box of a region's damage. 0 =
  // off (the face-level hysteresis only, as the paper).
  double cluster_spacings = 10;
};

// No noise dip reaches this many high thresholds (12 robust sigmas, about 8 sigmas of noise met
// head-on): a point that deep is damage however sparse its neighbours (a steep wall seen at a
// grazing angle), or an outlier, which a region of too few damaged points reports as ignored.
inline constexpr double kNoNoiseDip = 2;

// Which point clusters are damage (DamageSettings::cluster_spacings): cluster[i] is point i's
// cluster (spatial::PointClusters, ids from 0), depth[i] its signed depth (< 0 below the
// surface). A cluster is damage with at least min_deep points below -high, or (with
// `dip_rule`) one below -kNoNoiseDip x high. Returns a flag per cluster.
std::vector<uint8_t> DamageClusterFlags(std::span<const uint32_t> cluster,
                                        std::span<const double> depth, double high,
                                        uint64_t min_deep, bool dip_rule = true);

struct Region {
  std::vector<int32_t> faces;    // mesh face ids (ascending)
  std::vector<uint32_t> points;  // scan points projecting onto the region (offset input)
  uint64_t damaged_points = 0;   // of which below -threshold
};

struct SegmentationResult {
  std::vector<spatial::ClosestPoint> hits;  // #P projections of all registered points
  std::vector<Region> regions;
  std::vector<Region> ignored;  // below min_region_points
  uint64_t damaged_points = 0;
  uint64_t excess_points = 0;        // more than threshold above the surface
  uint64_t outside_alpha_boxes = 0;  // damaged by distance but rejected by the alpha test
  uint64_t filled_hole_faces = 0;
  uint64_t noise_points = 0;  // below the low threshold in clusters too small
  double noise_sigma_mm = 0;  // robust scale of the signed distances
  double high_threshold_mm = 0, low_threshold_mm = 0;  // used
};

// kMissing: material missing below the CAD surface (damage, the delta volume); kExcess: material
// above it (a bump, spatter: to machine off). kExcess mirrors every test: "deeper" means higher,
// and `excess_points` then counts the points below the surface.
enum class Side { kMissing, kExcess };

StatusOr<SegmentationResult> Segment(
    const spatial::ClosestPointIndex& index, std::span<const Vec3> registered_points,
    const DamageSettings& settings, const CancelToken* cancel = nullptr, Side side = Side::kMissing,
    const std::vector<spatial::ClosestPoint>* hits = nullptr, double spacing_mm = 0);
// `hits`: the points' projections when already known (a previous Segment's result.hits).
// `spacing_mm`: the scan's median nearest-neighbour spacing, for the point clusters
// (DamageSettings::cluster_spacings); 0 leaves them off. RESOURCE_EXHAUSTED from their grid.

}  // namespace deltavol::segmentation
