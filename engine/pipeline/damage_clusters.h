// Internal to the pipeline: the clusters of a region's damaged points, which bound the work of
// the refinement and of the scan construction to the damage. Mesh frame, mm.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::pipeline {

// A cluster's box and its deepest point's depth (mm, > 0).
struct DamageCluster {
  Aabb box;
  double depth = 0;
};

// The clusters of a region's points below the low threshold (`low`, at signed depth `depth`
// < 0 below the surface; points at most `link` apart: DamageSettings::cluster_spacings) that
// hold at least `min_deep` points below the high threshold `high` (the segmentation's
// hysteresis on the points, on the region's own points), or, with `dip_rule`, one below
// segmentation::kNoNoiseDip x high, as the segmentation keeps them. Noise dips below the
// thresholds a point at a time, far apart, so over a segment of long CAD triangles they do not
// stretch the box to the whole segment (the scan construction's grid, the refinement). None when
// link <= 0. `low` and `depth`: same length.
StatusOr<std::vector<DamageCluster>> DamageClusters(std::span<const Vec3> low,
                                                    std::span<const double> depth, double high,
                                                    double link, uint64_t min_deep, bool dip_rule);

// Each cluster's box grown by depth_factor x its depth + margin on every side.
std::vector<Aabb> GrownBoxes(std::span<const DamageCluster> clusters, double depth_factor,
                             double margin);

// The box of a region's damage: its clusters' boxes without the dip rule (DamageClusters); all
// of `low` when no cluster qualifies.
StatusOr<Aabb> DamageBox(std::span<const Vec3> low, std::span<const double> depth, double high,
                         double link, uint64_t min_deep);

// Whether two non-empty boxes overlap once grown by `margin`.
bool Overlap(const Aabb& a, const Aabb& b, double margin);

}  // namespace deltavol::pipeline
