// The baseline of closest_point_bench: what Open3D's RaycastingScene::ComputeClosestPoints does
// (field notes): an Embree scene with RTC_SCENE_FLAG_ROBUST, one rtcPointQuery per point in input
// order with an infinite radius, the point-triangle distance for every primitive the traversal
// visits, tbb::parallel_for over the points. No sorting, seeding, reordering or pre-rejection.
#pragma once

#include <memory>
#include <span>
#include <vector>

#include "common/geometry.h"

namespace deltavol::bench {

class NaiveClosest {
 public:
  explicit NaiveClosest(const TriangleMesh& mesh);
  ~NaiveClosest();
  // Distance and face of the closest point for each query.
  void Query(std::span<const Vec3> points, std::vector<double>* distance,
             std::vector<int32_t>* face) const;
  double build_seconds() const { return build_seconds_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  double build_seconds_ = 0;
};

}  // namespace deltavol::bench
