// The one description of every pipeline setting: its key (the settings JSON's and the proto's
// field name), type, default (PipelineSettings' initialiser), range and doc. The settings JSON
// (settings_json.h), the validation (ValidateSettings), the proto mapping (the daemon's
// service/convert.cc, by field name) and the docs table (docs/settings.md, SettingsMarkdown)
// all walk it, so adding a setting means one line here plus its use.
#pragma once

#include <array>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include "pipeline/pipeline.h"

namespace deltavol::pipeline {

// A numeric setting's valid values: [lo, hi], or (lo, hi] when lo_open; `note` follows the
// range in the error message. Booleans and enums have none.
struct Bounds {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false;
  const char* note = "";
};
inline constexpr Bounds kAny{};
inline constexpr Bounds kPositive{0, std::numeric_limits<double>::infinity(), true};
inline constexpr Bounds kNonNegative{0};
constexpr Bounds In(double lo, double hi, const char* note = "") { return {lo, hi, false, note}; }
constexpr Bounds InOpen(double lo, double hi) { return {lo, hi, true}; }

// "> 0", ">= 0", "[1, 1000]", "(0, 1]"; "" without bounds (settings_doc.cc). A number as the
// settings reference and the validation print it (%.10g).
std::string BoundsText(const Bounds& b);
std::string SettingNumber(double v);

// The names of an enum setting's values, as the JSON, the CLI and report.json spell them; the
// proto's enum values are the same names in upper case.
template <typename E>
struct EnumNames;
template <>
struct EnumNames<PipelineSettings::Registration::Method> {
  using E = PipelineSettings::Registration::Method;
  static constexpr std::array<std::pair<const char*, E>, 2> kValues{
      {{"robust", E::kRobust}, {"paper_icp", E::kPaperIcp}}};
};
template <>
struct EnumNames<registration::IcpSettings::Target> {
  using E = registration::IcpSettings::Target;
  static constexpr std::array<std::pair<const char*, E>, 2> kValues{
      {{"mesh_surface", E::kMeshSurface}, {"mesh_samples", E::kMeshSamples}}};
};
template <>
struct EnumNames<offset::OffsetSettings::Method> {
  using E = offset::OffsetSettings::Method;
  static constexpr std::array<std::pair<const char*, E>, 2> kValues{
      {{"least_squares", E::kLeastSquares}, {"paper", E::kPaper}}};
};
template <>
struct EnumNames<PipelineSettings::Construction::Mode> {
  using E = PipelineSettings::Construction::Mode;
  static constexpr std::array<std::pair<const char*, E>, 3> kValues{
      {{"auto", E::kAuto}, {"offset", E::kOffset}, {"scan", E::kScan}}};
};
template <>
struct EnumNames<PipelineSettings::OutputFrame> {
  using E = PipelineSettings::OutputFrame;
  static constexpr std::array<std::pair<const char*, E>, 2> kValues{
      {{"mesh", E::kMesh}, {"scan", E::kScan}}};
};

template <typename E>
const char* EnumName(E value) {
  for (const auto& [name, v] : EnumNames<E>::kValues) {
    if (v == value) return name;
  }
  return "?";
}
template <typename E>
std::optional<E> EnumFromName(std::string_view name) {
  for (const auto& [n, v] : EnumNames<E>::kValues) {
    if (name == n) return v;
  }
  return std::nullopt;
}
// "auto, offset or scan"
template <typename E>
std::string EnumChoices() {
  std::string out;
  const auto& values = EnumNames<E>::kValues;
  for (size_t i = 0; i < values.size(); ++i) {
    out += i == 0 ? "" : (i + 1 == values.size() ? " or " : ", ");
    out += values[i].first;
  }
  return out;
}

namespace schema {

// The settings of the scan and the mesh as read: welding, outlier removal (Sec. 4.1).
template <typename V>
void VisitInputs(PipelineSettings& s, V& v) {
  v.Section("weld", [&] {
    v.Field("relative_tolerance", s.weld.relative_tolerance, In(0, 0.01),
            "vertex merge distance / bounding-box diagonal");
  });
  v.Section("outliers", [&] {
    auto& o = s.outliers;
    v.Field("enabled", o.enabled, kAny, "radius outlier removal (Sec. 4.1)");
    v.Field("radius_mm", o.radius_mm, kNonNegative,
            "search radius; 0 = `spacing_factor` x median point spacing");
    v.Field("spacing_factor", o.spacing_factor, kPositive, "the automatic radius, in spacings");
    v.Field("min_neighbors", o.min_neighbors, In(1, 1000),
            "fewer neighbours within the radius: removed");
    v.Field("keep_scan_lines", o.keep_scan_lines, kAny,
            "unless two of them lie on a line through the point, on both sides (a wall seen at a "
            "grazing angle is sampled along scan lines only)");
  });
  v.Section("statistical_outliers", [&] {
    auto& o = s.statistical_outliers;
    v.Field("enabled", o.enabled, kAny, "statistical outlier removal after the radius one");
    v.Field("k", o.k, In(1, 1000), "neighbours whose mean distance is compared");
    v.Field("std_ratio", o.std_ratio, kPositive, "removed above mean + std_ratio x stddev");
  });
}

// The settings of registration (Sec. 4.1, Eq. 1).
template <typename V>
void VisitRegistration(PipelineSettings& s, V& v) {
  v.Section("registration", [&] {
    v.Field("enabled", s.registration.enabled, kAny,
            "false: the scan is used in the given pose (`--no-register`)");
    v.Field("method", s.registration.method, kAny,
            "`\"robust\"`: global alignment + robust point-to-plane; `\"paper_icp\"`: the paper's "
            "ICP (`--registration`)");
  });
  v.Section("icp", [&] {
    auto& i = s.icp;
    v.Field("target", i.target, kAny,
            "paper ICP: closest points on the mesh; `\"mesh_samples\"`: the paper's P_sampling");
    v.Field("samples", i.samples, In(100, 1e7), "mesh samples for `mesh_samples`");
    v.Field("max_points", i.max_points, In(10, 1e8), "scan points per iteration (strided subset)");
    v.Field("max_iterations", i.max_iterations, In(1, 10000), "iterations at most");
    v.Field("relative_tolerance", i.relative_tolerance, kNonNegative,
            "stop when the RMS changes less than this fraction");
    v.Field("trim_fraction", i.trim_fraction, InOpen(0, 1),
            "closest share of correspondences kept (trimmed ICP)");
  });
  v.Section("robust_registration", [&] {
    auto& r = s.robust_registration;
    v.Field("global", r.global, kAny,
            "search all principal-axes hypotheses unless `--initial-transform` is given");
    v.Field("voxel_mm", r.voxel_mm, kNonNegative,
            "> 0: fine iterations on voxel centroids (the last ones on `final_points`)");
    v.Field("coarse_points", r.coarse_points, In(6, 1e7),
            "points per hypothesis: all of them score it and run its last 2 iterations, an eighth "
            "of them the others");
    v.Field("coarse_iterations", r.coarse_iterations, In(1, 10000),
            "iterations per pose hypothesis");
    v.Field("max_points", r.max_points, In(6, 1e8), "subset for the fine iterations");
    v.Field("max_iterations", r.max_iterations, In(1, 10000), "fine iterations at most");
    v.Field("final_iterations", r.final_iterations, In(1, 100),
            "with `final_points` (their residuals give the inlier statistics)");
    v.Field("tolerance_mm", r.tolerance_mm, kNonNegative,
            "stop when the RMS point move along the normals is below this");
    v.Field("tukey_c", r.tukey_c, kPositive, "Tukey cut-off in robust sigmas");
    v.Field("min_sigma_mm", r.min_sigma_mm, kPositive, "floor of the robust scale");
    v.Field("inlier_distance_mm", r.inlier_distance_mm, kNonNegative, "0 = max(3 sigma, 0.05 mm)");
    v.Field("min_inlier_fraction", r.min_inlier_fraction, In(0, 1),
            "fewer inliers at the end, or in the best pose hypothesis, or a fine fit that does not "
            "settle: \"the scan does not match this part\" (exit 3)");
    v.Field(
        "turn_step_deg", r.turn_step_deg, In(0, 30),
        "when the one free pose direction is a turn about an axis (a part of revolution), turns "
        "over the full circle at this step are scored by the fit's Tukey cost and the best is "
        "settled again: coarse facets fix the turn too weakly for Gauss-Newton; 0 = off");
    v.Field("turn_points", r.turn_points, In(6, 1e7),
            "the points whose residual the turn changes most, which score it");
    v.Field("final_points", r.final_points, kNonNegative,
            "the last iterations run on every point of a scan up to this size, on a strided subset "
            "of this size above it (their pose error, `registration.translation_stddev_mm` / "
            "`rotation_stddev_deg`, stays far below the noise; the cost stops growing with the "
            "scan); 0 = every point");
  });
}

// The settings of damaged points and segments (Secs. 4.2-4.3), refinement of coarse segments.
template <typename V>
void VisitSegmentation(PipelineSettings& s, V& v) {
  v.Section("damage", [&] {
    auto& d = s.damage;
    v.Field("threshold_mm", d.threshold_mm, kNonNegative,
            "0 = automatic (below); > 0: fixed high threshold, low = `low_fraction` x high "
            "(`--threshold-mm`)");
    v.Field("low_fraction", d.low_fraction, InOpen(0, 1), "low / high for a fixed threshold");
    v.Field("high_sigmas", d.high_sigmas, kPositive,
            "automatic: high threshold = 6 x the robust noise sigma of the signed distances");
    v.Field("low_sigmas", d.low_sigmas, kPositive, "automatic: low threshold = 3 x sigma");
    v.Field("min_threshold_mm", d.min_threshold_mm, kPositive, "floor of the automatic thresholds");
    v.Field("alpha", d.alpha, kNonNegative,
            "the paper's bounding-box expansion coefficient; 0 = test off");
    v.Field("min_region_points", d.min_region_points, kNonNegative,
            "smaller regions are reported as ignored");
    v.Field("fill_holes", d.fill_holes, kAny, "faces enclosed by a region join it");
    v.Field("dilate", d.dilate, kAny, "one ring of faces around a region, and around pinch edges");
    v.Field("cluster_spacings", d.cluster_spacings, In(0, 100),
            "hysteresis on the points first: points below the low threshold form clusters (at most "
            "this x the scan's median spacing apart), and only clusters with `min_region_points` "
            "points below the high threshold, or one below twice it, are damage; noise dips "
            "(scanner noise runs along the rays) neither seed nor join a region "
            "(`segmentation.noise_points` counts them); 0 = off");
  });
  v.Section("refine", [&] {
    auto& f = s.refine;
    v.Field("enabled", f.enabled, kAny, "refine coarse segments (below) and segment them again");
    v.Field("min_internal_nodes", f.min_internal_nodes, In(0, 1e6),
            "a segment with fewer internal nodes, or without boundary, is coarse");
    v.Field("edge_factor", f.edge_factor, kPositive,
            "refined edge length / median point spacing (about 4 points per refined face; the edge "
            "target grows while the median refined face is smaller than its eighth squared, as on "
            "split CAD strips)");
    v.Field("max_triangles", f.max_triangles, In(1, 1e8),
            "refinement larger than this is refused (RESOURCE_EXHAUSTED)");
    v.Field("long_edges", f.long_edges, kAny,
            "also refine a segment with nodes but edges longer than 2 x edge_factor x the spacing "
            "of its own damaged points, when its unrefined fit confirms damage; a refined shell "
            "failing the check falls back to the unrefined fit (warning)");
  });
}

// The settings of offset (Sec. 4.4, Algorithm 1), excess, shells (Sec. 4.5), the choice of
// construction.
template <typename V>
void VisitConstruction(PipelineSettings& s, V& v) {
  v.Section("offset", [&] {
    auto& o = s.offset;
    v.Field("method", o.method, kAny,
            "`\"paper\"`: Algorithm 1 (`--offset`); [accuracy.md](accuracy.md) compares them");
    v.Field("smoothness", o.smoothness, kPositive,
            "least squares: membrane weight per point per node");
    v.Field("max_iterations", o.max_iterations, In(1, 100000), "Algorithm 1 iterations");
    v.Field("tolerance_mm", o.tolerance_mm, kNonNegative,
            "Algorithm 1: stop when the mean node move is below this");
    v.Field("sharp_edge_deg", o.sharp_edge_deg, In(0, 89),
            "least squares: a segment whose adjacent faces turn by more than this is offset along "
            "one common direction (damage across sharp edges); 0 = never");
    v.Field("significance_sigmas", o.significance_sigmas, In(0, 10),
            "least squares: nodes fitted less than this many times their offset's noise (scan "
            "noise / sqrt(points on the node)) below the CAD surface go back on it; 0 = keep them");
  });
  v.Section("excess", [&] {
    v.Field("enabled", s.excess.enabled, kAny,
            "also segment material above the surface into excess regions");
  });
  v.Section("volume", [&] {
    auto& o = s.volume;
    v.Field("flatten_boundary", o.flatten_boundary, kAny,
            "boundary flattening (Fig. 14); applies only with `clip_at_surface` false");
    v.Field(
        "clip_at_surface", o.clip_at_surface, kAny,
        "cut the damaged surface where it crosses the CAD surface (zero level of the node offsets) "
        "and keep the part below; false: nodes fitted above the surface are put back on it");
    v.Field("check_self_intersections", o.check_self_intersections, kAny,
            "ray-cast every shell edge against the shell");
  });
  v.Section("construction", [&] {
    auto& c = s.construction;
    v.Field("mode", c.mode, kAny,
            "`\"offset\"`: every region from its offset fit (the paper's method); `\"scan\"`: "
            "every region from its scan points (volume/scan_shell.h); `\"auto\"`: the scan where "
            "the offset shell fails its check or misfits (below); `--construction`");
    v.Field("misfit_sigmas", c.misfit_sigmas, In(1, 100),
            "auto: a deep point farther than this x sigma from the offset shell misfits");
    v.Field("max_misfit_fraction", c.max_misfit_fraction, In(0, 1),
            "auto: more misfitting deep points than this share: the scan construction");
    v.Field("wall_deg", c.wall_deg, In(10, 89),
            "auto: a fitted face turned more than this from its CAD face is a wall");
    v.Field("max_wall_share", c.max_wall_share, In(0, 1),
            "auto: walls over more than this share of the offset fit's damaged area: the scan "
            "construction (a height field places a wall of slope θ only to within the node spacing "
            "× tan θ)");
    v.Field("max_steep_point_share", c.max_steep_point_share, In(0, 1),
            "auto: more than this share of a region's damaged scan points on walls steeper than "
            "`wall_deg` (their depths span more over a cube of 2 point spacings than such a slope "
            "can; from the scan, before any fit): the scan construction without an offset fit "
            "(fitted only if the scan construction fails); 1 = off");
  });
}

// The settings of the scan construction, the outputs, the report, the frame and threads.
template <typename V>
void VisitOutputs(PipelineSettings& s, V& v) {
  v.Section("scan", [&] {
    auto& c = s.scan;
    v.Field("voxel_factor", c.voxel_factor, In(0.1, 10),
            "grid step = this x the region's spacing (the median area spacing of the points around "
            "it), at least `scan.min_voxel_mm`");
    v.Field("min_voxel_mm", c.min_voxel_mm, In(1e-4, 10), "the smallest grid step");
    v.Field("depth_steps", c.depth_steps, In(0, 1000),
            "the grid step is at most the damage's depth (95th percentile of its damaged points) / "
            "this: flat triangles cut ~h^2/8R from a surface of radius R; 0 = no such bound");
    v.Field("max_grid_nodes", c.max_grid_nodes, In(1000, 2e8, " (about 14 bytes each)"),
            "memory bound (about 14 B per node); past it the step grows, with a warning");
    v.Field("kernel_factor", c.kernel_factor, In(1, 20),
            "sphere-fit kernel radius = this x spacing (at least 4 sigma; the nearest 12-24 points "
            "where sparser)");
    v.Field("normal_factor", c.normal_factor, In(1, 20),
            "normal PCA radius = this x spacing (at least 6 sigma; 16 nearest where sparser)");
    v.Field("snap_sigmas", c.snap_sigmas, In(0, 20),
            "the scanned surface within this x sigma (at least 0.1 voxel) of the CAD surface is "
            "the CAD surface");
    v.Field("unseen_factor", c.unseen_factor, In(1, 100),
            "unseen: no scan point within this x the region's spacing");
    v.Field("min_points", c.min_points, In(10, 1e8),
            "fewer oriented points around a region: FAILED_PRECONDITION (`scan`) or the offset fit "
            "with a warning (`auto`)");
    v.Field("min_seed_points", c.min_seed_points, In(1, 1e6),
            "damaged points a delta component needs to be a region");
  });
  v.Section("outputs", [&] {
    auto& o = s.outputs;
    v.Field("threemf", o.threemf, kAny, "also write `delta.3mf` (`--outputs 3mf`, below)");
    v.Field("deviation_ply", o.deviation_ply, kAny,
            "also write `deviation.ply` (`--outputs ply`, below)");
    v.Field("html", o.html, kAny, "report.html: one self-contained printable page");
  });
  v.Section("report", [&] {
    v.Field("density_g_cm3", s.report.density_g_cm3, In(0, 30, " g/cm^3 (0 = no mass)"),
            "> 0: the delta's mass in report.json (`total_mass_g`, per region `mass_g`); [0, 30] "
            "(`--density-g-cm3`: in (0, 30])");
  });
  v.Top("output_frame", s.output_frame, kAny,
        "`\"scan\"`: outputs in the scan's frame (`--output-frame`)");
  v.Top("threads", s.threads, In(0, 1024, " (0 = all cores)"),
        "worker threads of the job (0 = all cores)");
}

}  // namespace schema

// Calls v.Section(key, body) for each stage, v.Field(key, ref, bounds, doc) for each of its
// settings, and v.Top(key, ref, bounds, doc) for the two top-level ones. `s` is modified only by
// the visitor.
template <typename V>
void VisitSettings(PipelineSettings& s, V& v) {
  schema::VisitInputs(s, v);
  schema::VisitRegistration(s, v);
  schema::VisitSegmentation(s, v);
  schema::VisitConstruction(s, v);
  schema::VisitOutputs(s, v);
}

}  // namespace deltavol::pipeline
