// A volume uncertainty per region, one standard deviation from the sources the job
// measures, plus a bound for what the scanner did not see:
//   noise         sigma x s x sqrt(A): the volume integrates the fitted surface's height over the
//                 opening A, and a fit that is linear in the points (the least-squares offset, the
//                 sphere fits) keeps the integral of independent noise of sigma at a density of
//                 1 / s^2 points per area (s: the median point spacing) at sigma sqrt(A s^2);
//   registration  A x (t + r theta): the pose's standard deviations (translation t along its worst
//                 direction, rotation theta, RegistrationResult sensitivity) move the CAD surface
//                 under the region by up to that; r is the region's distance from the registered
//                 scan's centroid;
//   coverage      unseen area x max depth / 2: the volume under a surface no station saw is a
//                 guess (volume/scan_shell.h fills it), bounded by half of what it could hold.
// total = sqrt(noise^2 + registration^2) + coverage. Over all regions: noise in quadrature, the
// other two linearly (one pose, one scanner). Not included: systematic effects (the bias the
// threshold's rim and the noise give, docs/accuracy.md).
#pragma once

#include "common/geometry.h"

namespace deltavol::pipeline {

struct VolumeUncertainty {
  double noise_mm3 = 0;
  double registration_mm3 = 0;
  double coverage_mm3 = 0;
  double total_mm3 = 0;
};

struct UncertaintyInputs {
  double area_mm2 = 0;  // the region's opening on the CAD surface
  double unseen_area_mm2 = 0;
  double max_depth_mm = 0;
  Vec3 centroid = Vec3::Zero();  // mesh frame
  double noise_sigma_mm = 0;
  double spacing_mm = 0;  // median point spacing
  double translation_stddev_mm = 0;
  double rotation_stddev_deg = 0;
  Vec3 scan_centroid = Vec3::Zero();  // registered scan, mesh frame
};

VolumeUncertainty RegionUncertainty(const UncertaintyInputs& in);

// Sum over regions as above.
VolumeUncertainty TotalUncertainty(const std::vector<VolumeUncertainty>& regions);

}  // namespace deltavol::pipeline
