// ValidateSettings (pipeline.h): every range check of PipelineSettings in one place, so that the
// daemon rejects bad settings at Submit with the key named, before any work is queued.
#include <cmath>
#include <string>

#include "pipeline/pipeline.h"

namespace deltavol::pipeline {
namespace {

// Collects the first violation; keys are the settings-JSON paths ("damage.low_fraction").
class Checker {
 public:
  void Require(bool ok, const char* key, const char* what) {
    if (!ok && status_.ok())
      status_ = InvalidArgumentError(std::string("settings: ") + key + " " + what);
  }
  void Positive(double v, const char* key) {
    Require(std::isfinite(v) && v > 0, key, "must be > 0");
  }
  void NonNegative(double v, const char* key) {
    Require(std::isfinite(v) && v >= 0, key, "must be >= 0");
  }
  void Between(double v, double lo, double hi, const char* key, const char* what) {
    Require(std::isfinite(v) && v >= lo && v <= hi, key, what);
  }
  Status status() const { return status_; }

 private:
  Status status_;
};

}  // namespace

Status ValidateSettings(const PipelineSettings& s) {
  Checker c;
  c.Between(s.weld.relative_tolerance, 0, 0.01, "weld.relative_tolerance", "must be in [0, 0.01]");
  c.NonNegative(s.outliers.radius_mm, "outliers.radius_mm");
  c.Positive(s.outliers.spacing_factor, "outliers.spacing_factor");
  c.Require(s.outliers.min_neighbors >= 1 && s.outliers.min_neighbors <= 1000,
            "outliers.min_neighbors", "must be in [1, 1000]");
  c.Require(s.statistical_outliers.k >= 1 && s.statistical_outliers.k <= 1000,
            "statistical_outliers.k", "must be in [1, 1000]");
  c.Positive(s.statistical_outliers.std_ratio, "statistical_outliers.std_ratio");
  c.Require(s.icp.samples >= 100 && s.icp.samples <= 10'000'000, "icp.samples",
            "must be in [100, 10000000]");
  c.Require(s.icp.max_points >= 10 && s.icp.max_points <= 100'000'000, "icp.max_points",
            "must be in [10, 100000000]");
  c.Require(s.icp.max_iterations >= 1 && s.icp.max_iterations <= 10000, "icp.max_iterations",
            "must be in [1, 10000]");
  c.NonNegative(s.icp.relative_tolerance, "icp.relative_tolerance");
  c.Require(s.icp.trim_fraction > 0 && s.icp.trim_fraction <= 1, "icp.trim_fraction",
            "must be in (0, 1]");
  const auto& r = s.robust_registration;
  c.NonNegative(r.voxel_mm, "robust_registration.voxel_mm");
  c.Require(r.coarse_points >= 6 && r.coarse_points <= 10'000'000,
            "robust_registration.coarse_points", "must be in [6, 10000000]");
  c.Require(r.coarse_iterations >= 1 && r.coarse_iterations <= 10000,
            "robust_registration.coarse_iterations", "must be in [1, 10000]");
  c.Require(r.max_points >= 6 && r.max_points <= 100'000'000, "robust_registration.max_points",
            "must be in [6, 100000000]");
  c.Require(r.max_iterations >= 1 && r.max_iterations <= 10000,
            "robust_registration.max_iterations", "must be in [1, 10000]");
  c.Require(r.final_iterations >= 1 && r.final_iterations <= 100,
            "robust_registration.final_iterations", "must be in [1, 100]");
  c.NonNegative(r.tolerance_mm, "robust_registration.tolerance_mm");
  c.Positive(r.tukey_c, "robust_registration.tukey_c");
  c.Positive(r.min_sigma_mm, "robust_registration.min_sigma_mm");
  c.NonNegative(r.inlier_distance_mm, "robust_registration.inlier_distance_mm");
  c.Between(r.min_inlier_fraction, 0, 1, "robust_registration.min_inlier_fraction",
            "must be in [0, 1]");
  c.Between(r.turn_step_deg, 0, 30, "robust_registration.turn_step_deg", "must be in [0, 30]");
  c.Require(r.turn_points >= 6 && r.turn_points <= 10'000'000, "robust_registration.turn_points",
            "must be in [6, 10000000]");
  c.Require(r.final_points == 0 || (r.final_points >= 1000 && r.final_points <= 1'000'000'000),
            "robust_registration.final_points", "must be 0 (every point) or in [1000, 1e9]");
  const auto& d = s.damage;
  c.NonNegative(d.threshold_mm, "damage.threshold_mm");
  c.Require(d.low_fraction > 0 && d.low_fraction <= 1, "damage.low_fraction", "must be in (0, 1]");
  c.Positive(d.high_sigmas, "damage.high_sigmas");
  c.Require(d.low_sigmas > 0 && d.low_sigmas <= d.high_sigmas, "damage.low_sigmas",
            "must be in (0, damage.high_sigmas]");
  c.Positive(d.min_threshold_mm, "damage.min_threshold_mm");  // as Segment requires
  c.Between(d.cluster_spacings, 0, 100, "damage.cluster_spacings", "must be in [0, 100]");
  c.NonNegative(d.alpha, "damage.alpha");
  c.Require(s.refine.min_internal_nodes <= 1'000'000, "refine.min_internal_nodes",
            "must be <= 1000000");
  c.Positive(s.refine.edge_factor, "refine.edge_factor");
  c.Require(s.refine.max_triangles >= 1 && s.refine.max_triangles <= 100'000'000,
            "refine.max_triangles", "must be in [1, 100000000]");
  c.Positive(s.offset.smoothness, "offset.smoothness");
  c.Require(s.offset.max_iterations >= 1 && s.offset.max_iterations <= 100000,
            "offset.max_iterations", "must be in [1, 100000]");
  c.NonNegative(s.offset.tolerance_mm, "offset.tolerance_mm");
  c.Between(s.offset.sharp_edge_deg, 0, 89, "offset.sharp_edge_deg", "must be in [0, 89]");
  c.Between(s.offset.significance_sigmas, 0, 10, "offset.significance_sigmas",
            "must be in [0, 10]");
  c.Between(s.construction.misfit_sigmas, 1, 100, "construction.misfit_sigmas",
            "must be in [1, 100]");
  c.Between(s.construction.max_misfit_fraction, 0, 1, "construction.max_misfit_fraction",
            "must be in [0, 1]");
  c.Between(s.construction.wall_deg, 10, 89, "construction.wall_deg", "must be in [10, 89]");
  c.Between(s.construction.max_wall_share, 0, 1, "construction.max_wall_share",
            "must be in [0, 1]");
  c.Between(s.construction.max_steep_point_share, 0, 1, "construction.max_steep_point_share",
            "must be in [0, 1]");
  const auto& sc = s.scan;
  c.Between(sc.voxel_factor, 0.1, 10, "scan.voxel_factor", "must be in [0.1, 10]");
  c.Between(sc.min_voxel_mm, 1e-4, 10, "scan.min_voxel_mm", "must be in [0.0001, 10]");
  c.Between(sc.depth_steps, 0, 1000, "scan.depth_steps", "must be in [0, 1000]");
  c.Require(sc.max_grid_nodes >= 1000 && sc.max_grid_nodes <= 200'000'000, "scan.max_grid_nodes",
            "must be in [1000, 200000000] (about 14 bytes each)");
  c.Between(sc.kernel_factor, 1, 20, "scan.kernel_factor", "must be in [1, 20]");
  c.Between(sc.normal_factor, 1, 20, "scan.normal_factor", "must be in [1, 20]");
  c.Between(sc.snap_sigmas, 0, 20, "scan.snap_sigmas", "must be in [0, 20]");
  c.Between(sc.unseen_factor, 1, 100, "scan.unseen_factor", "must be in [1, 100]");
  c.Require(sc.min_points >= 10 && sc.min_points <= 100'000'000, "scan.min_points",
            "must be in [10, 100000000]");
  c.Require(sc.min_seed_points >= 1 && sc.min_seed_points <= 1'000'000, "scan.min_seed_points",
            "must be in [1, 1000000]");
  c.Between(s.report.density_g_cm3, 0, 30, "report.density_g_cm3",
            "must be in [0, 30] g/cm^3 (0 = no mass)");
  c.Require(s.threads >= 0 && s.threads <= 1024, "threads", "must be in [0, 1024] (0 = all cores)");
  return c.status();
}

}  // namespace deltavol::pipeline
