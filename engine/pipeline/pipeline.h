// The delta-volume pipeline of the paper, end to end (Fig. 3): preprocessing (outlier removal),
// registration (ICP), damaged-point extraction, mesh-segment extraction, iterative mesh offset,
// merge into closed volumes with boundary flattening. `deltavol run` and the daemon run exactly
// this function.
//
// Frames: the mesh is in the CAD frame, the scan in its own frame; results are in the CAD frame
// and registration.T_mesh_scan maps scan points into it. Units: mm.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "mesh/weld.h"
#include "offset/mesh_offset.h"
#include "pipeline/uncertainty.h"
#include "preprocess/outlier_removal.h"
#include "registration/icp.h"
#include "registration/robust_registration.h"
#include "segmentation/segmentation.h"
#include "volume/delta_volume.h"
#include "volume/scan_shell.h"

namespace deltavol::spatial {
class ClosestPointIndex;
}

namespace deltavol::pipeline {

// In report.json and in the result cache's key: bumped whenever the same inputs and settings
// give other results (what each version changed: docs/report.md, "Pipeline versions").
inline constexpr const char* kPipelineVersion = "0.9.3";

// Every stage's settings; maps 1:1 to the settings JSON (settings_json.h) and to the proto.
struct PipelineSettings {
  mesh::WeldSettings weld;
  preprocess::RadiusOutlierSettings outliers;
  preprocess::StatisticalOutlierSettings statistical_outliers;
  struct Registration {
    bool enabled = true;  // false: the scan is used in the pose given (--no-register)
    // kRobust: global alignment + robust point-to-plane (robust_registration.h);
    // kPaperIcp: the paper's point-to-point ICP from the given pose (icp.h).
    enum class Method { kRobust, kPaperIcp };
    Method method = Method::kRobust;
  } registration;
  registration::IcpSettings icp;
  registration::RobustSettings robust_registration;
  segmentation::DamageSettings damage;
  // Refinement of coarse segments: a region with fewer than min_internal_nodes
  // internal nodes (Algorithm 1 keeps boundary nodes fixed, so it has nothing to move), or with no
  // boundary at all (it covers a whole closed component), is refined to edges of edge_factor x
  // the median point spacing and segmented again at that level before the offset. The refined
  // faces (between h^2/8 and h^2/2) then hold about (factor / 2)^2 = 4 points on average, so the
  // hysteresis growth over edge-adjacent faces stays connected; at 3 (2.25 points) a chip across
  // a CAD box's edge fell apart into noise-sized pieces (docs/accuracy.md).
  // long_edges: a segment with nodes enough but edges longer than 2 h, h = edge_factor x the
  // spacing of its own damaged points (sqrt of the area per point, at least the median
  // spacing), is refined too when its unrefined fit confirms damage (a dent inside long thin
  // CAD triangles, e.g. at the edge of a bore); if a refined shell fails the output check the
  // unrefined fit is reported, with a warning.
  struct Refine {
    bool enabled = true;
    bool long_edges = true;
    uint64_t min_internal_nodes = 4;
    double edge_factor = 4.0;
    uint64_t max_triangles = 2'000'000;
  } refine;
  offset::OffsetSettings offset;
  // Excess material (bumps, spatter): regions above the CAD surface, reported apart from the
  // delta volume (material to machine off), never part of it.
  struct Excess {
    bool enabled = true;
  } excess;
  volume::VolumeSettings volume;
  // How each region's shell is built:
  //  kOffset: the CAD segment's nodes moved along their normals (Algorithm 1 or the least-squares
  //           fit), a height field over the segment: excellent for wear and dents;
  //  kScan:   the damaged surface reconstructed from the region's own scan points
  //           (volume/scan_shell.h): walls, notches, chips around edges;
  //  kAuto:   the scan construction at once when the region's scan shows steep walls
  //           (max_steep_point_share); else the offset fit first, and the scan construction
  //           when the offset cannot represent the region: more than max_misfit_fraction of its
  //           damaged points (deeper than the high threshold) lie farther than misfit_sigmas x
  //           the noise from the fitted shell, or the fitted shell fails the output check, or
  //           its walls are steep (below). Regions whose grids would overlap a region built
  //           from the scan are built from the scan with it (one grid, no double count).
  // Excess regions (bumps) always use the offset construction.
  struct Construction {
    enum class Mode { kAuto, kOffset, kScan };
    Mode mode = Mode::kAuto;
    double misfit_sigmas = 10;
    // A fit that follows the damage leaves (almost) no deep point 10 sigma off it, a pocket's
    // walls leave a few percent: the threshold lies between (docs/accuracy.md, "Measurements
    // behind the code").
    double max_misfit_fraction = 0.01;
    // ... or the offset fit's walls are steep: more than max_wall_share of its damaged surface
    // (by area) turns more than wall_deg from the CAD surface under it. A height field over the
    // segment places a wall of slope theta only to within the node spacing x tan(theta)
    // (tan 75 = 3.7). Drafted pocket walls exceed the share, chips across an edge (whose ball
    // the offset follows) and dents stay below it (docs/accuracy.md, "Measurements behind the
    // code").
    double wall_deg = 75;
    double max_wall_share = 0.4;
    // Before any fit: more than this share of the region's damaged scan points on walls steeper
    // than wall_deg (segmentation/wall_share.h: their depths span more over a cell of 2 point
    // spacings than such a slope can) sends it to the scan construction without an offset fit
    // (fitted later only if the scan construction fails). 1 = off. The threshold separates the
    // regions the offset represents from most machined pockets (docs/accuracy.md).
    double max_steep_point_share = 0.25;
  } construction;
  volume::ScanShellSettings scan;
  // Frame of the output shells, centroids and boxes: the mesh (CAD) frame, or the scan's frame
  // (where a DED cell prints the part as it is fixtured for scanning).
  enum class OutputFrame { kMesh, kScan };
  OutputFrame output_frame = OutputFrame::kMesh;
  // Files beyond the default minimum (delta.stl, region-<k>.stl, excess-<k>.stl, report.json),
  // delta.3mf (every region one object, lib3mf; pipeline/outputs.h) and deviation.ply
  // (the scan with its signed distance, region and class per point, coloured; deviation.h).
  struct Outputs {
    bool threemf = false;
    bool deviation_ply = false;
    bool html = false;  // report.html (pipeline/report_html.h)
  } outputs;
  // The report's mass of the delta: volume x density (g/cm^3, e.g. 7.9 for a stainless steel,
  // 4.43 Ti-6Al-4V, 8.2 Inconel 718); 0 = no mass reported. [0, 30].
  struct Report {
    double density_g_cm3 = 0;
  } report;
  int threads = 0;  // worker threads of the job's task arena; 0 = all cores
};

struct RegionResult {
  int id = 0;
  volume::DeltaVolume volume;
  uint64_t points = 0;          // scan points that drove the offset
  uint64_t damaged_points = 0;  // of which below -threshold
  uint64_t triangles_segment = 0;
  int offset_iterations = 0;
  bool offset_converged = false;
  double offset_last_move_mm = 0;
  // "offset" or "scan" (PipelineSettings::Construction), and why: "setting", "offset fit
  // represents the region", "offset misfit", "offset shell invalid", "grid shared with a scan
  // region", or the reason the scan construction was not used.
  std::string construction = "offset";
  std::string construction_reason;
  // The offset fit's misfit and wall share (Construction), when it was fitted: a region sent to
  // the scan construction first (steep walls in its scan, or mode scan) is not.
  bool offset_fitted = true;
  double misfit_fraction = 0;  // of the offset fit (share of deep points beyond misfit_sigmas)
  double wall_share = 0;       // of the offset fit: share of its damaged area steeper than wall_deg
  double steep_point_share = 0;   // of its damaged scan points on walls (max_steep_point_share)
  double scan_area_mm2 = 0;       // scan construction: the shell's faces on the scanned surface
  double unseen_area_mm2 = 0;     // of which no scan point lies near (occlusion): warned
  double voxel_mm = 0;            // scan construction: the grid step
  uint64_t grid_nodes = 0;        // the nodes of its grid (volume/grid_box.h)
  bool grid_rebuilt = false;      // built again on the full grid (ScanShellResult::grid_rebuilt)
  VolumeUncertainty uncertainty;  // of volume.volume_mm3 (pipeline/uncertainty.h)
};

struct IgnoredRegion {
  uint64_t triangles = 0;
  uint64_t damaged_points = 0;
  double max_depth_mm = 0;  // of the fitted surface, when it got that far
  std::string reason;
};

struct PipelineResult {
  uint64_t scan_points = 0;
  uint64_t outliers_removed = 0;  // radius outlier removal
  uint64_t statistical_outliers_removed = 0;
  double outlier_radius_mm = 0;
  double median_spacing_mm = 0;
  registration::RegistrationResult registration;
  double registration_sigma_mm = 0;  // robust residual scale (robust method)
  double hypothesis_score = 0;       // coarse alignment: best and runner-up inlier fractions
  double runner_up_score = 0;
  double translation_stddev_mm = 0;  // sensitivity of the fit (robust method)
  double rotation_stddev_deg = 0;
  int free_dofs = 0;
  bool turn_searched = false;      // the free turn about an axis was searched (robust)
  double turn_deg = 0;             // and turned by this much
  bool rotation_searched = false;  // the three free turns of a near-sphere were searched
  double rotation_deg = 0;         // and rotated by this much (0: none was clearly better)
  uint64_t damaged_points = 0;
  uint64_t excess_points = 0;
  uint64_t outside_alpha_boxes = 0;
  uint64_t filled_hole_faces = 0;
  uint64_t noise_points = 0;     // below the low threshold in too small point clusters
  uint64_t refined_regions = 0;  // coarse regions refined and segmented again
  uint64_t scan_regions = 0;     // regions built by the scan construction
  double noise_sigma_mm = 0;
  double high_threshold_mm = 0, low_threshold_mm = 0;
  std::vector<RegionResult> regions;
  std::vector<IgnoredRegion> ignored_regions;
  double total_volume_mm3 = 0;
  VolumeUncertainty total_uncertainty;  // of total_volume_mm3
  std::vector<RegionResult> excess_regions;
  double total_excess_volume_mm3 = 0;
  std::vector<std::pair<std::string, double>> timings_s;  // stage name, seconds, in order
  // Parts of the stages, summed over regions, in first-seen order: registration.global /
  // .turn_search / .fine / .final, offset.refine (refining coarse segments and segmenting again),
  // offset.fit, offset.shell (closing the fitted surface), shell_check (self-intersections),
  // scan_shell and its parts scan_shell.<part> (volume/scan_shell.h).
  std::vector<std::pair<std::string, double>> substage_timings_s;
  std::vector<std::string> warnings;
  // Per input scan point (outputs.deviation_ply or html only, else empty): 0 kept, 1 removed by the
  // radius outlier removal, 2 by the statistical one.
  std::vector<uint8_t> point_removed;
};

// `mesh` must be welded (mesh::WeldMesh). INVALID_ARGUMENT for bad settings or inputs (empty
// scan, empty mesh); FAILED_PRECONDITION when the scan does not match the part; CANCELLED when
// `cancel` fires; INTERNAL / RESOURCE_EXHAUSTED if third-party
// code throws (caught here, the job boundary).
// `initial_T_mesh_scan`, when given, is the first guess of the pose (no global search).
StatusOr<PipelineResult> Run(
    const TriangleMesh& mesh, const PointCloud& scan, const PipelineSettings& settings,
    const std::optional<registration::Transform>& initial_T_mesh_scan = std::nullopt,
    const ProgressFn& progress = nullptr, const CancelToken* cancel = nullptr);

// Same, with the reference mesh's index built beforehand (the daemon's BVH cache keeps one per
// reference mesh); the mesh is index.mesh(), welded.
StatusOr<PipelineResult> Run(
    const spatial::ClosestPointIndex& index, const PointCloud& scan,
    const PipelineSettings& settings,
    const std::optional<registration::Transform>& initial_T_mesh_scan = std::nullopt,
    const ProgressFn& progress = nullptr, const CancelToken* cancel = nullptr);

// OK, or INVALID_ARGUMENT naming the first setting out of range by its settings-JSON key
// ("settings: damage.low_fraction must be in (0, 1]"). Run calls it first.
Status ValidateSettings(const PipelineSettings& settings);

// All regions' shells in one mesh (for delta.stl).
TriangleMesh MergeShells(const PipelineResult& result);

}  // namespace deltavol::pipeline
