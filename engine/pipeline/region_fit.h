// Internal to the pipeline: stages 5-6 of the paper (Sec. 4.4, Algorithm 1; Secs. 4.4-4.5) for
// one segmentation region: its offset fit and closed shell, on a refinement of its CAD segment
// where the CAD triangles are long, as candidates for the choice of construction
// (construction.h). A region whose scan shows steep walls goes to the scan construction first,
// and is fitted only if that fails (LateFit). Mesh frame, mm.
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "mesh/topology.h"
#include "pipeline/candidate.h"
#include "pipeline/pipeline.h"
#include "segmentation/segmentation.h"

namespace deltavol::spatial {
class ClosestPointIndex;
}

namespace deltavol::pipeline {

// The damage settings of a second segmentation that keeps the thresholds `first` derived (its
// high and low thresholds fixed).
segmentation::DamageSettings SameThresholds(const segmentation::DamageSettings& base,
                                            const segmentation::SegmentationResult& first);

// Appends a segmentation's ignored regions (too few damaged points) to r->ignored_regions.
void AddIgnored(const std::vector<segmentation::Region>& ignored, const std::string& reason,
                PipelineResult* r);

// Which side of the CAD surface a region's material lies on. Excess regions are the mirror image
// of missing ones: reversed faces and normals turn material above the CAD surface into material
// "below" it, so the same offset and shell apply (outward oriented).
using Side = segmentation::Side;

class RegionFitter {
 public:
  // `seg`: the (missing-side) segmentation of `registered`, whose noise and thresholds every
  // region uses; `spacing`: the scan's median point spacing (mm, > 0). All are borrowed and must
  // outlive the fitter; `r` receives ignored regions, warnings and sub-stage timings.
  RegionFitter(const spatial::ClosestPointIndex& index, std::span<const Vec3> registered,
               const segmentation::SegmentationResult& seg, double spacing,
               const PipelineSettings& s, const CancelToken* cancel, PipelineResult* r);

  // Region k of `found` (a segmentation on `side`), as the construction mode says: the offset
  // candidates of its fit (FitRegion), or, in auto and scan mode on the missing side, one
  // scan-first candidate per damage cluster when its scan shows steep walls. Appends to `out`.
  Status AddCandidates(const segmentation::SegmentationResult& found, size_t k, Side side,
                       std::vector<Candidate>* out);

  // The offset candidates of region k of `found`: its fit, refined where its CAD triangles are
  // long (each refined region a candidate), or its place among the ignored ones.
  Status FitRegion(const segmentation::SegmentationResult& found, size_t k, Side side,
                   std::vector<Candidate>* out);

  // The late fit of a candidate sent to the scan construction first, when that failed: the
  // candidates fitted from its segmentation region of `seg` (the missing side).
  StatusOr<std::vector<Candidate>> LateFit(const Candidate& c);

 private:
  struct Refinement;

  StatusOr<Fitted> Fit(const mesh::Submesh& in_sub, std::span<const Vec3> in_normals,
                       std::span<const Vec3> pts, Side side);
  Status Record(Fitted fitted, uint64_t damaged, std::span<const Vec3> pts, Side side,
                std::vector<Candidate>* out);
  double RefineEdge(const segmentation::SegmentationResult& found, const segmentation::Region& reg,
                    const mesh::Submesh& sub, std::span<const Vec3> pts, Side side, bool* coarse);
  Status FitRefined(const segmentation::SegmentationResult& found, const segmentation::Region& reg,
                    const mesh::Submesh& sub, std::span<const Vec3> sub_normals,
                    std::span<const Vec3> pts, double h, std::optional<Fitted> unrefined,
                    bool confirmed_on_all, Side side, std::vector<Candidate>* out);
  StatusOr<Refinement> Refine(const segmentation::SegmentationResult& found,
                              const segmentation::Region& reg, const mesh::Submesh& sub,
                              std::span<const Vec3> pts, double h, Side side);
  std::vector<Vec3> RefinedNormals(const TriangleMesh& fine, const mesh::MeshTopology& topo);
  Status ScanFirst(const segmentation::SegmentationResult& found, size_t k,
                   std::vector<Candidate>* out);

  const spatial::ClosestPointIndex& index_;
  const TriangleMesh& mesh_;
  std::span<const Vec3> registered_;
  const segmentation::SegmentationResult& seg_;
  double spacing_;
  const PipelineSettings& s_;
  const CancelToken* cancel_;
  PipelineResult* r_;
  std::vector<Vec3> normals_;                        // of mesh_
  std::vector<std::array<Vec3, 3>> corner_normals_;  // of mesh_, computed when first needed
};

}  // namespace deltavol::pipeline
