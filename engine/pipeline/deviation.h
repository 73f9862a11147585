// The scan against the CAD, point by point: deviation.ply, the colour deviation map
// that inspection tools (CloudCompare, MeshLab, Geomagic Control X) open as a scalar field.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "pipeline/pipeline.h"

namespace deltavol::spatial {
class ClosestPointIndex;
}

namespace deltavol::pipeline {

enum class PointClass : uint8_t {
  kFit = 0,      // within the low threshold of the CAD surface
  kDamaged = 1,  // below it, inside a delta region's box
  kExcess = 2,   // above it, inside an excess region's box
  kNoise = 3,    // beyond the threshold, in no region (ignored as noise)
  kOutlier = 4,  // removed by the outlier removal
};

struct DeviationCloud {
  std::vector<Vec3> points;            // #P every input scan point, output frame (mm)
  std::vector<float> signed_distance;  // #P to the CAD surface after registration, mm; < 0
                                       // below it (material to add), > 0 above (excess)
  std::vector<int32_t> region;         // #P id of the point's region of its class, -1 none
  std::vector<uint8_t> point_class;    // #P PointClass
  // Colour map: diverging, blue at -range_mm, grey at 0, red at +range_mm (clamped beyond):
  // range = max(2 x the high threshold, the 99th percentile of |signed distance| over the
  // damaged and excess points).
  double range_mm = 0;
  uint64_t counts[5] = {0, 0, 0, 0, 0};  // per PointClass
};

// `result` must come from Run with settings.outputs.deviation_ply (its point_removed); the
// index is the CAD's, `scan` the job's input scan (scan frame). A point belongs to a region when
// it lies within the region shell's box grown by the low threshold and two median spacings.
// Parallel (the distance queries); results do not depend on the thread count.
StatusOr<DeviationCloud> ComputeDeviation(const spatial::ClosestPointIndex& cad,
                                          const PointCloud& scan, const PipelineResult& result,
                                          const PipelineSettings& settings,
                                          const CancelToken* cancel = nullptr);

// Binary little-endian PLY: float x y z, float signed_distance, int region, uchar class, uchar
// red green blue; header comments state the units, frame, classes and colour range.
std::string EncodeDeviationPly(const DeviationCloud& cloud, const std::string& frame);

// The colour of a signed distance on the map above (RGB).
std::array<uint8_t, 3> DeviationColour(double signed_distance_mm, double range_mm);

}  // namespace deltavol::pipeline
