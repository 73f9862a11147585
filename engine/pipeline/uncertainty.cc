#include "pipeline/uncertainty.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace deltavol::pipeline {

VolumeUncertainty RegionUncertainty(const UncertaintyInputs& in) {
  VolumeUncertainty u;
  const double area = std::max(in.area_mm2, 0.0);
  u.noise_mm3 = std::max(in.noise_sigma_mm, 0.0) * std::max(in.spacing_mm, 0.0) * std::sqrt(area);
  const double lever = (in.centroid - in.scan_centroid).norm();
  u.registration_mm3 = area * (std::max(in.translation_stddev_mm, 0.0) +
                               lever * std::max(in.rotation_stddev_deg, 0.0) * M_PI / 180);
  u.coverage_mm3 = std::max(in.unseen_area_mm2, 0.0) * std::max(in.max_depth_mm, 0.0) / 2;
  u.total_mm3 = std::hypot(u.noise_mm3, u.registration_mm3) + u.coverage_mm3;
  return u;
}

VolumeUncertainty TotalUncertainty(const std::vector<VolumeUncertainty>& regions) {
  VolumeUncertainty t;
  double noise2 = 0;
  for (const VolumeUncertainty& u : regions) {
    noise2 += u.noise_mm3 * u.noise_mm3;
    t.registration_mm3 += u.registration_mm3;
    t.coverage_mm3 += u.coverage_mm3;
  }
  t.noise_mm3 = std::sqrt(noise2);
  t.total_mm3 = std::hypot(t.noise_mm3, t.registration_mm3) + t.coverage_mm3;
  return t;
}

}  // namespace deltavol::pipeline
