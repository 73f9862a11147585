// Ray casting against a triangle mesh (Embree 3, behind a PIMPL). Used to simulate scans and to
// integrate volumes numerically (deltavol synth). Thread-safe for queries. Mesh frame, mm.
#pragma once

#include <memory>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::spatial {

struct RayHit {
  double t;      // distance along the (unit) direction
  int32_t face;  // mesh face id
};

class RayCaster {
 public:
  static StatusOr<std::unique_ptr<RayCaster>> Build(const TriangleMesh& mesh);
  ~RayCaster();

  // Every crossing of the ray origin + t * dir (dir normalised here), t in (0, t_max), sorted by
  // t. Hits closer than 1e-9 of the scene size to the previous one (a ray through a shared edge
  // or vertex hits each triangle there) are merged, so the parity of the list tells inside from
  // outside for a closed mesh.
  std::vector<RayHit> AllHits(const Vec3& origin, const Vec3& dir,
                              double t_max = std::numeric_limits<double>::infinity()) const;

  const TriangleMesh& mesh() const;

 private:
  struct Impl;
  explicit RayCaster(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::spatial
