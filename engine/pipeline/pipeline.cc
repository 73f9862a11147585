#include "pipeline/pipeline.h"

#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <exception>
#include <memory>
#include <new>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "pipeline/candidate.h"
#include "pipeline/construction.h"
#include "pipeline/input_checks.h"
#include "pipeline/region_fit.h"
#include "pipeline/stage_timer.h"
#include "preprocess/outlier_removal.h"
#include "spatial/closest_point_index.h"

namespace deltavol::pipeline {
namespace {

Status Cancelled(const CancelToken* cancel) {
  return cancel && cancel->cancelled() ? CancelledError("job cancelled") : OkStatus();
}

// The inputs every stage needs: a mesh with triangles, a scan with finite points in its units.
Status CheckInputs(const TriangleMesh& mesh, const PointCloud& scan) {
  if (mesh.faces.empty()) return InvalidArgumentError("the reference mesh has no triangles");
  if (scan.points.empty()) return InvalidArgumentError("the scan has no points");
  DELTAVOL_RETURN_IF_ERROR(ValidatePoints(scan.points, "scan point"));
  return CheckUnits(mesh, scan.points);
}

// 1. Preprocessing (Sec. 4.1): radius outlier removal, then the statistical one. Returns the
// scan's clean points (scan frame); r gets the counts, the spacing and, for the deviation
// outputs, each input point's class (1: radius outlier, 2: statistical).
StatusOr<std::vector<Vec3>> Preprocess(const PointCloud& scan, const PipelineSettings& s,
                                       PipelineResult* r) {
  DELTAVOL_ASSIGN_OR_RETURN(auto outliers,
                            preprocess::RemoveRadiusOutliers(scan.points, s.outliers));
  std::vector<Vec3> clean;
  clean.reserve(scan.points.size() - outliers.removed);
  for (size_t i = 0; i < scan.points.size(); ++i) {
    if (outliers.keep[i]) clean.push_back(scan.points[i]);
  }
  DELTAVOL_ASSIGN_OR_RETURN(auto stat,
                            preprocess::RemoveStatisticalOutliers(clean, s.statistical_outliers));
  if (stat.removed > 0) {
    size_t w = 0;
    for (size_t i = 0; i < clean.size(); ++i) {
      if (stat.keep[i]) clean[w++] = clean[i];
    }
    clean.resize(w);
  }
  if (s.outputs.deviation_ply || s.outputs.html) {
    r->point_removed.assign(scan.points.size(), 0);
    for (size_t i = 0, c = 0; i < scan.points.size(); ++i) {
      if (!outliers.keep[i]) {
        r->point_removed[i] = 1;
      } else if (stat.removed > 0 && !stat.keep[c++]) {
        r->point_removed[i] = 2;
      }
    }
  }
  r->statistical_outliers_removed = stat.removed;
  r->outliers_removed = outliers.removed;
  r->outlier_radius_mm = outliers.radius_mm;
  r->median_spacing_mm = outliers.median_spacing_mm;
  if (clean.size() < 3) {
    return InvalidArgumentError("fewer than 3 scan points survive outlier removal");
  }
  return clean;
}

// The robust registration's pose quality and its warnings, into r.
void TakeRobust(const registration::RobustResult& robust, PipelineResult* r) {
  r->registration = robust.fit;
  r->registration_sigma_mm = robust.sigma_mm;
  r->hypothesis_score = robust.hypothesis_score;
  r->runner_up_score = robust.runner_up_score;
  r->translation_stddev_mm = robust.translation_stddev_mm;
  r->rotation_stddev_deg = robust.rotation_stddev_deg;
  r->free_dofs = robust.free_dofs;
  for (const auto& [part, seconds] : robust.timings_s) {
    AddSubstage(r, "registration." + part, seconds);
  }
  r->turn_searched = robust.turn_searched;
  r->turn_deg = robust.turn_deg;
  r->rotation_searched = robust.rotation_searched;
  r->rotation_deg = robust.rotation_deg;
  if (robust.free_dofs > 0) {
    r->warnings.push_back("registration: " + std::to_string(robust.free_dofs) +
                          " pose direction(s) are not constrained by the surface (a symmetric "
                          "part): equivalent poses give the same delta volume");
  }
  if (robust.hypothesis >= 0 && robust.runner_up_score > 0.95 * robust.hypothesis_score) {
    r->warnings.push_back("registration: another pose fits almost as well (inlier fraction " +
                          std::to_string(robust.runner_up_score) + " vs " +
                          std::to_string(robust.hypothesis_score) + "): the part may be symmetric");
  }
}

// 2. Registration (Sec. 4.1, Eq. 1; robust by default): r->registration.T_mesh_scan, and the
// clean points mapped by it into the mesh frame.
StatusOr<std::vector<Vec3>> Register(std::span<const Vec3> clean,
                                     const spatial::ClosestPointIndex& index,
                                     const PipelineSettings& s,
                                     const std::optional<registration::Transform>& initial,
                                     const CancelToken* cancel, PipelineResult* r) {
  const registration::Transform T0 = initial.value_or(registration::Transform::Identity());
  r->registration.T_mesh_scan = T0;
  if (s.registration.enabled &&
      s.registration.method == PipelineSettings::Registration::Method::kPaperIcp) {
    DELTAVOL_ASSIGN_OR_RETURN(r->registration,
                              registration::RegisterIcp(clean, index, s.icp, T0, cancel));
  } else if (s.registration.enabled) {
    DELTAVOL_ASSIGN_OR_RETURN(auto robust,
                              registration::RegisterRobust(clean, index, s.robust_registration,
                                                           initial.has_value(), T0, cancel));
    TakeRobust(robust, r);
  }
  if (s.registration.enabled && !r->registration.converged) {
    r->warnings.push_back("registration did not converge in " +
                          std::to_string(r->registration.iterations) + " iterations");
  }
  return registration::TransformPoints(r->registration.T_mesh_scan, clean);
}

// 3-4. Damaged points (Sec. 4.2) and the mesh segments under them (Sec. 4.3), on the missing
// side; `spacing`: the point clusters' (DamageSettings::cluster_spacings).
StatusOr<segmentation::SegmentationResult> FindDamage(const spatial::ClosestPointIndex& index,
                                                      std::span<const Vec3> registered,
                                                      const PipelineSettings& s, double spacing,
                                                      const CancelToken* cancel,
                                                      PipelineResult* r) {
  DELTAVOL_ASSIGN_OR_RETURN(auto seg,
                            segmentation::Segment(index, registered, s.damage, cancel,
                                                  segmentation::Side::kMissing, nullptr, spacing));
  r->damaged_points = seg.damaged_points;
  r->excess_points = seg.excess_points;
  r->outside_alpha_boxes = seg.outside_alpha_boxes;
  r->filled_hole_faces = seg.filled_hole_faces;
  r->noise_points = seg.noise_points;
  r->noise_sigma_mm = seg.noise_sigma_mm;
  r->high_threshold_mm = seg.high_threshold_mm;
  r->low_threshold_mm = seg.low_threshold_mm;
  AddIgnored(seg.ignored, "too few damaged points", r);
  return seg;
}

// Excess material (Sec. 4.2 mirrored): points above the surface, with the thresholds of `seg`.
StatusOr<segmentation::SegmentationResult> FindExcess(const spatial::ClosestPointIndex& index,
                                                      std::span<const Vec3> registered,
                                                      const segmentation::SegmentationResult& seg,
                                                      const PipelineSettings& s, double spacing,
                                                      const CancelToken* cancel,
                                                      PipelineResult* r) {
  DELTAVOL_ASSIGN_OR_RETURN(
      auto ex, segmentation::Segment(index, registered, SameThresholds(s.damage, seg), cancel,
                                     segmentation::Side::kExcess, &seg.hits, spacing));
  AddIgnored(ex.ignored, "excess: too few points above the surface", r);
  return ex;
}

// 5-6. Offset (Sec. 4.4, Algorithm 1) and delta volume (Secs. 4.4-4.5), region by region: the
// candidates of every region of `found` (RegionFitter).
Status FitRegions(RegionFitter& fitter, const segmentation::SegmentationResult& found, Side side,
                  const ProgressFn& progress, const CancelToken* cancel,
                  std::vector<Candidate>* out) {
  for (size_t k = 0; k < found.regions.size(); ++k) {
    DELTAVOL_RETURN_IF_ERROR(Cancelled(cancel));
    if (progress) progress("offset", 0.5 + 0.45 * static_cast<double>(k) / found.regions.size());
    DELTAVOL_RETURN_IF_ERROR(fitter.AddCandidates(found, k, side, out));
  }
  return OkStatus();
}

// Each region's volume uncertainty and the total's (pipeline/uncertainty.h), in the mesh frame.
void AddUncertainties(std::span<const Vec3> registered, double spacing, PipelineResult* r) {
  Vec3 scan_centroid = Vec3::Zero();
  for (const Vec3& p : registered) scan_centroid += p;
  scan_centroid /= static_cast<double>(registered.size());
  std::vector<VolumeUncertainty> all;
  for (auto* list : {&r->regions, &r->excess_regions}) {
    for (RegionResult& reg : *list) {
      UncertaintyInputs u;
      u.area_mm2 = reg.volume.area_mm2;
      u.unseen_area_mm2 = reg.unseen_area_mm2;
      u.max_depth_mm = reg.volume.max_depth_mm;
      u.centroid = reg.volume.centroid;
      u.noise_sigma_mm = r->noise_sigma_mm;
      u.spacing_mm = spacing;
      u.translation_stddev_mm = r->translation_stddev_mm;
      u.rotation_stddev_deg = r->rotation_stddev_deg;
      u.scan_centroid = scan_centroid;
      reg.uncertainty = RegionUncertainty(u);
      if (list == &r->regions) all.push_back(reg.uncertainty);
    }
  }
  r->total_uncertainty = TotalUncertainty(all);
}

// Shells, centroids and boxes into the scan frame: p_scan = T_mesh_scan^-1 p_mesh.
void ToScanFrame(PipelineResult* r) {
  const registration::Transform T = r->registration.T_mesh_scan.inverse();
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  for (auto* list : {&r->excess_regions, &r->regions}) {
    for (RegionResult& reg : *list) {
      for (Vec3& v : reg.volume.shell.vertices) v = R * v + t;
      reg.volume.centroid = R * reg.volume.centroid + t;
      reg.volume.bbox = ComputeAabb(reg.volume.shell.vertices);
    }
  }
}

// The paper's Fig. 3, stage by stage. `prebuilt` (may be null) is the mesh's index built
// beforehand (the daemon's BVH cache).
StatusOr<PipelineResult> RunPipeline(const TriangleMesh& mesh,
                                     const spatial::ClosestPointIndex* prebuilt,
                                     const PointCloud& scan, const PipelineSettings& s,
                                     const std::optional<registration::Transform>& initial,
                                     const ProgressFn& progress, const CancelToken* cancel) {
  auto report = [&](const char* stage, double f) {
    if (progress) progress(stage, f);
  };
  DELTAVOL_RETURN_IF_ERROR(CheckInputs(mesh, scan));
  PipelineResult r;
  r.scan_points = scan.points.size();
  StageTimer timer(&r);
  report("preprocess", 0.0);  // 1. outlier removal
  DELTAVOL_ASSIGN_OR_RETURN(const std::vector<Vec3> clean, Preprocess(scan, s, &r));
  timer.Done("preprocess");
  DELTAVOL_RETURN_IF_ERROR(Cancelled(cancel));
  report("index", 0.1);
  std::unique_ptr<spatial::ClosestPointIndex> owned;
  if (prebuilt == nullptr) {
    DELTAVOL_ASSIGN_OR_RETURN(owned, spatial::ClosestPointIndex::Build(mesh));
  }
  const spatial::ClosestPointIndex& index = prebuilt ? *prebuilt : *owned;
  timer.Done("index");
  DELTAVOL_RETURN_IF_ERROR(CheckClosedReference(index.mesh(), index.topology()));
  report("registration", 0.15);  // 2. the scan into the mesh frame
  DELTAVOL_ASSIGN_OR_RETURN(const std::vector<Vec3> registered,
                            Register(clean, index, s, initial, cancel, &r));
  timer.Done("registration");
  DELTAVOL_RETURN_IF_ERROR(Cancelled(cancel));
  report("segmentation", 0.4);  // 3-4. damaged points and their mesh segments
  const double spacing =
      r.median_spacing_mm > 0 ? r.median_spacing_mm : preprocess::MedianSpacing(registered);
  DELTAVOL_ASSIGN_OR_RETURN(const auto seg, FindDamage(index, registered, s, spacing, cancel, &r));
  timer.Done("segmentation");
  // 5-6. each region's offset fit and shell (scan-first regions wait for stage 7)
  RegionFitter fitter(index, registered, seg, spacing, s, cancel, &r);
  std::vector<Candidate> missing, excess;
  DELTAVOL_RETURN_IF_ERROR(FitRegions(fitter, seg, Side::kMissing, progress, cancel, &missing));
  if (s.excess.enabled) {
    DELTAVOL_ASSIGN_OR_RETURN(const auto ex,
                              FindExcess(index, registered, seg, s, spacing, cancel, &r));
    DELTAVOL_RETURN_IF_ERROR(FitRegions(fitter, ex, Side::kExcess, progress, cancel, &excess));
  }
  timer.Done("offset_and_volume");
  report("construction", 0.9);  // 7. each region's construction, uncertainty, frame
  const ConstructionInputs in{
      &index, registered, &seg, spacing, &s, [&](const Candidate& c) { return fitter.LateFit(c); },
      cancel};
  DELTAVOL_RETURN_IF_ERROR(FinishRegions(in, std::move(missing), false, &r));
  DELTAVOL_RETURN_IF_ERROR(FinishRegions(in, std::move(excess), true, &r));
  AddUncertainties(registered, spacing, &r);
  if (s.output_frame == PipelineSettings::OutputFrame::kScan) ToScanFrame(&r);
  if (!r.ignored_regions.empty()) {
    r.warnings.push_back(std::to_string(r.ignored_regions.size()) +
                         " candidate region(s) ignored as noise (see ignored_regions)");
  }
  timer.Done("construction");
  report("done", 1.0);
  return r;
}

// The job boundary: the stages run in the job's own task arena (the caller's when it already has
// the concurrency asked for: the daemon runs each job's loading and stages in one arena), and
// exceptions from TBB, Embree or the allocator end here as a status.
StatusOr<PipelineResult> RunInArena(const TriangleMesh& mesh,
                                    const spatial::ClosestPointIndex* prebuilt,
                                    const PointCloud& scan, const PipelineSettings& settings,
                                    const std::optional<registration::Transform>& initial,
                                    const ProgressFn& progress, const CancelToken* cancel) {
  DELTAVOL_RETURN_IF_ERROR(ValidateSettings(settings));
  StatusOr<PipelineResult> out = InternalError("pipeline did not run");
  auto stages = [&] {
    out = RunPipeline(mesh, prebuilt, scan, settings, initial, progress, cancel);
  };
  const int wanted = settings.threads > 0 ? settings.threads : tbb::info::default_concurrency();
  try {
    if (tbb::this_task_arena::max_concurrency() == wanted) {
      stages();
    } else {
      tbb::task_arena arena(wanted);
      arena.execute(stages);
    }
  } catch (const std::bad_alloc&) {
    return ResourceExhaustedError("out of memory while computing the delta volume");
  } catch (const std::exception& e) {
    return InternalError(std::string("internal error: ") + e.what());
  }
  return out;
}

}  // namespace

StatusOr<PipelineResult> Run(const TriangleMesh& mesh, const PointCloud& scan,
                             const PipelineSettings& settings,
                             const std::optional<registration::Transform>& initial,
                             const ProgressFn& progress, const CancelToken* cancel) {
  return RunInArena(mesh, nullptr, scan, settings, initial, progress, cancel);
}

StatusOr<PipelineResult> Run(const spatial::ClosestPointIndex& index, const PointCloud& scan,
                             const PipelineSettings& settings,
                             const std::optional<registration::Transform>& initial,
                             const ProgressFn& progress, const CancelToken* cancel) {
  return RunInArena(index.mesh(), &index, scan, settings, initial, progress, cancel);
}

TriangleMesh MergeShells(const PipelineResult& result) {
  TriangleMesh all;
  for (const RegionResult& r : result.regions) {
    const int32_t base = static_cast<int32_t>(all.vertices.size());
    all.vertices.insert(all.vertices.end(), r.volume.shell.vertices.begin(),
                        r.volume.shell.vertices.end());
    for (const Tri& f : r.volume.shell.faces)
      all.faces.emplace_back(f[0] + base, f[1] + base, f[2] + base);
  }
  return all;
}

}  // namespace deltavol::pipeline
