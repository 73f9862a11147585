// Internal to the pipeline: a damaged region between its offset fit (region_fit.h) and the choice
// of its construction (construction.h). Mesh frame, mm.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/geometry.h"
#include "mesh/submesh.h"
#include "offset/mesh_offset.h"
#include "pipeline/pipeline.h"
#include "volume/delta_volume.h"

namespace deltavol::pipeline {

// One region's offset fit (Algorithm 1 or the least-squares offset) and its closed shell.
struct Fitted {
  mesh::Submesh sub;
  offset::OffsetResult off;
  volume::DeltaVolume dv;
  bool checked = false;  // dv.self_intersections counted
};

// The output check of a shell that will be reported (self-intersections through the BVH), once.
void CheckShell(const PipelineSettings& s, Fitted* f, PipelineResult* r);

// A region kept after its offset fit, before its construction is chosen.
struct Candidate {
  Fitted fitted;
  bool has_fit = true;  // false: sent to the scan construction first, for `reason`
  size_t region = 0;    // its segmentation region (for the late fit when has_fit is false)
  std::string reason;
  double steep_points = 0;  // the region's share of damaged points on steep walls
  bool reported = false;    // a late-fitted candidate, reported already (FinishRegions)
  uint64_t damaged = 0;
  size_t points = 0;
  Aabb box;                // its points below the low threshold (mesh frame)
  std::vector<Vec3> deep;  // its points below the high threshold
};

}  // namespace deltavol::pipeline
