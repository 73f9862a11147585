// Internal to the pipeline: the choice of each region's construction
// (PipelineSettings::Construction) and the regions built from the scan (volume/scan_shell.h).
// The offset fit of a region stays its shell where it represents the region; a region whose fit
// misfits its points, fails the output check or has walls steeper than the offset can follow is
// built from its scan points instead, on one grid per group of overlapping regions. Mesh frame,
// mm.
#pragma once

#include <functional>
#include <span>
#include <vector>

#include "common/cancel.h"
#include "common/status.h"
#include "pipeline/candidate.h"
#include "pipeline/pipeline.h"
#include "segmentation/segmentation.h"

namespace deltavol::spatial {
class ClosestPointIndex;
}

namespace deltavol::pipeline {

// The offset fit of a candidate sent to the scan construction first (RegionFitter::LateFit).
using LateFit = std::function<StatusOr<std::vector<Candidate>>(const Candidate&)>;

// What every region's construction reads; all borrowed.
struct ConstructionInputs {
  const spatial::ClosestPointIndex* index = nullptr;      // of the reference mesh
  std::span<const Vec3> registered;                       // the clean scan in the mesh frame
  const segmentation::SegmentationResult* seg = nullptr;  // the missing side's segmentation
  double spacing = 0;                                     // the scan's median spacing (mm)
  const PipelineSettings* settings = nullptr;
  LateFit late_fit;
  const CancelToken* cancel = nullptr;
};

// Chooses each candidate's construction, builds the regions taken from the scan (one grid per
// group of overlapping ones) and adds every region to r->regions (r->excess_regions when
// `excess`: those keep their offset fit) in the order of the candidates, with its warnings.
Status FinishRegions(const ConstructionInputs& in, std::vector<Candidate> cands, bool excess,
                     PipelineResult* r);

}  // namespace deltavol::pipeline
