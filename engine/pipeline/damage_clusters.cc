#include "pipeline/damage_clusters.h"

#include <algorithm>

#include "segmentation/segmentation.h"
#include "spatial/point_grid.h"

namespace deltavol::pipeline {

StatusOr<std::vector<DamageCluster>> DamageClusters(std::span<const Vec3> low,
                                                    std::span<const double> depth, double high,
                                                    double link, uint64_t min_deep, bool dip_rule) {
  if (low.empty() || !(link > 0)) return std::vector<DamageCluster>{};
  DELTAVOL_ASSIGN_OR_RETURN(const std::vector<uint32_t> cluster, spatial::PointClusters(low, link));
  const std::vector<uint8_t> damage =
      segmentation::DamageClusterFlags(cluster, depth, high, min_deep, dip_rule);
  std::vector<DamageCluster> all(damage.size());
  for (size_t i = 0; i < low.size(); ++i) {
    all[cluster[i]].box.Extend(low[i]);
    all[cluster[i]].depth = std::max(all[cluster[i]].depth, -depth[i]);
  }
  std::vector<DamageCluster> out;
  for (size_t c = 0; c < all.size(); ++c) {
    if (damage[c]) out.push_back(all[c]);
  }
  return out;
}

std::vector<Aabb> GrownBoxes(std::span<const DamageCluster> clusters, double depth_factor,
                             double margin) {
  std::vector<Aabb> boxes;
  for (const DamageCluster& c : clusters) {
    const Vec3 grow = Vec3::Constant(depth_factor * c.depth + margin);
    boxes.push_back({c.box.min - grow, c.box.max + grow});
  }
  return boxes;
}

StatusOr<Aabb> DamageBox(std::span<const Vec3> low, std::span<const double> depth, double high,
                         double link, uint64_t min_deep) {
  Aabb box, all;
  for (const Vec3& p : low) all.Extend(p);
  DELTAVOL_ASSIGN_OR_RETURN(const auto clusters,
                            DamageClusters(low, depth, high, link, min_deep, false));
  for (const DamageCluster& c : clusters) box.Extend(c.box.min), box.Extend(c.box.max);
  return box.empty() ? all : box;
}

bool Overlap(const Aabb& a, const Aabb& b, double margin) {
  return !a.empty() && !b.empty() && (a.min.array() - margin <= b.max.array()).all() &&
         (b.min.array() - margin <= a.max.array()).all();
}

}  // namespace deltavol::pipeline
