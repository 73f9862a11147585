// The pictures of report.html, rendered headless by the program itself: Embree ray
// casting of the CAD mesh into a small raster (orthographic, Lambert shading), each surface
// point coloured by the deviation of its nearest scan point (pipeline/deviation.h's map), the
// regions outlined; and per region a cross-section through its centroid showing the CAD
// (black), the scan points near the plane (blue) and the delta shell (red). Mesh (CAD) frame.
#pragma once

#include <vector>

#include "common/cancel.h"
#include "common/status.h"
#include "pipeline/deviation.h"
#include "pipeline/report_html.h"

namespace deltavol::spatial {
class ClosestPointIndex;
}

namespace deltavol::pipeline {

// part.png (the whole part), region-<k>.png (looking at region k along its CAD normal) and
// section-<k>.png for every region. INTERNAL if Embree or libpng fails.
StatusOr<std::vector<HtmlPicture>> RenderPictures(const spatial::ClosestPointIndex& cad,
                                                  const PipelineResult& result,
                                                  const PipelineSettings& settings,
                                                  const DeviationCloud& deviation,
                                                  const CancelToken* cancel = nullptr);

}  // namespace deltavol::pipeline
