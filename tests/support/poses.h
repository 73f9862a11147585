// Comparing rigid transforms (4 x 4, rotation and translation) in the registration tests.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "common/geometry.h"

namespace deltavol::testing {

// The mean distance between a p and b p over `pts` (mm): how far apart two poses put the
// points that matter.
inline double MeanDisplacement(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b,
                               const std::vector<Vec3>& pts) {
  double s = 0;
  for (const Vec3& p : pts) {
    s += ((a.topLeftCorner<3, 3>() * p + a.topRightCorner<3, 1>()) -
          (b.topLeftCorner<3, 3>() * p + b.topRightCorner<3, 1>()))
             .norm();
  }
  return s / pts.size();
}

}  // namespace deltavol::testing
