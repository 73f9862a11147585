#include "pipeline/report.h"

#include "common/json_writer.h"
#include "pipeline/settings_json.h"
#include "pipeline/settings_schema.h"

namespace deltavol::pipeline {
namespace {

void WriteBox(JsonWriter& w, const char* key, const Aabb& b) {
  w.Key(key);
  w.BeginObject();
  w.DoubleArray("min", b.min.data(), 3);
  w.DoubleArray("max", b.max.data(), 3);
  w.EndObject();
}

void WriteInput(JsonWriter& w, const char* key, const InputSummary& in, const char* count_name) {
  w.Key(key);
  w.BeginObject();
  w.Field("path", in.path);
  w.Field("format", in.format);
  w.Field((std::string("input_") + count_name).c_str(), in.input_count);
  w.Field(count_name, in.used_count);
  WriteBox(w, "bbox", in.bbox);
  w.EndObject();
}

void WriteUncertainty(JsonWriter& w, const char* key, const VolumeUncertainty& u) {
  w.Key(key);
  w.BeginObject();
  w.Field("noise", u.noise_mm3);
  w.Field("registration", u.registration_mm3);
  w.Field("coverage", u.coverage_mm3);
  w.Field("total", u.total_mm3);
  w.EndObject();
}

void WriteRegions(JsonWriter& w, const char* key, const std::vector<RegionResult>& regions,
                  const std::vector<std::string>& files, double density_g_cm3) {
  w.Key(key);
  w.BeginArray();
  for (const RegionResult& reg : regions) {
    const auto& v = reg.volume;
    w.BeginObject();
    w.Field("id", static_cast<int64_t>(reg.id));
    if (static_cast<size_t>(reg.id) < files.size()) w.Field("file", files[reg.id]);
    w.Field("volume_mm3", v.volume_mm3);
    WriteUncertainty(w, "volume_uncertainty_mm3", reg.uncertainty);
    if (density_g_cm3 > 0) w.Field("mass_g", v.volume_mm3 * density_g_cm3 * 1e-3);
    w.Field("area_mm2", v.area_mm2);
    w.Field("max_depth_mm", v.max_depth_mm);
    w.Field("mean_depth_mm", v.mean_depth_mm);
    w.DoubleArray("centroid", v.centroid.data(), 3);
    WriteBox(w, "bbox", v.bbox);
    w.Field("points", reg.points);
    w.Field("damaged_points", reg.damaged_points);
    w.Field("triangles", static_cast<uint64_t>(v.shell.faces.size()));
    w.Field("segment_triangles", reg.triangles_segment);
    w.Field("closed", v.closed);
    w.Field("self_intersections", v.self_intersections);
    w.Field("valid", v.valid());
    w.Field("flattened_boundary_nodes", v.flattened_nodes);
    w.Field("construction", reg.construction);
    w.Field("construction_reason", reg.construction_reason);
    if (reg.offset_fitted) {
      w.Field("offset_misfit_fraction", reg.misfit_fraction);
      w.Field("offset_wall_share", reg.wall_share);
    }
    w.Field("steep_point_share", reg.steep_point_share);
    if (reg.construction == "scan") {
      w.Key("scan");
      w.BeginObject();
      w.Field("voxel_mm", reg.voxel_mm);
      w.Field("grid_nodes", static_cast<int64_t>(reg.grid_nodes));
      w.Field("grid_rebuilt", reg.grid_rebuilt);
      w.Field("scan_area_mm2", reg.scan_area_mm2);
      w.Field("unseen_area_mm2", reg.unseen_area_mm2);
      w.EndObject();
    }
    w.Key("offset");
    w.BeginObject();
    w.Field("iterations", static_cast<int64_t>(reg.offset_iterations));
    w.Field("converged", reg.offset_converged);
    w.Field("last_mean_move_mm", reg.offset_last_move_mm);
    w.EndObject();
    w.EndObject();
  }
  w.EndArray();
}

// "preprocess" and "registration" (with the pose's sensitivity).
void WritePreprocessAndRegistration(JsonWriter& w, const PipelineSettings& settings,
                                    const PipelineResult& r) {
  w.Key("preprocess");
  w.BeginObject();
  w.Field("scan_points", r.scan_points);
  w.Field("outliers_removed", r.outliers_removed);
  w.Field("statistical_outliers_removed", r.statistical_outliers_removed);
  w.Field("outlier_radius_mm", r.outlier_radius_mm);
  w.Field("median_spacing_mm", r.median_spacing_mm);
  w.EndObject();
  w.Key("registration");
  w.BeginObject();
  const Eigen::Matrix<double, 4, 4, Eigen::RowMajor> T = r.registration.T_mesh_scan;
  const Eigen::Matrix<double, 4, 4, Eigen::RowMajor> T_inv = r.registration.T_mesh_scan.inverse();
  w.MatrixRows("T_mesh_scan", T.data(), 4, 4);
  w.MatrixRows("T_scan_mesh", T_inv.data(), 4, 4);
  w.Field("rms_mm", r.registration.rms_mm);
  w.Field("iterations", static_cast<int64_t>(r.registration.iterations));
  w.Field("converged", r.registration.converged);
  w.Field("inlier_fraction", r.registration.inlier_fraction);
  w.Field("points_used", r.registration.points_used);
  w.Field("method",
          settings.registration.enabled ? EnumName(settings.registration.method) : "none");
  w.Field("residual_sigma_mm", r.registration_sigma_mm);
  w.Field("hypothesis_score", r.hypothesis_score);
  w.Field("runner_up_score", r.runner_up_score);
  w.Key("sensitivity");
  w.BeginObject();
  w.Field("translation_stddev_mm", r.translation_stddev_mm);
  w.Field("rotation_stddev_deg", r.rotation_stddev_deg);
  w.Field("free_dofs", static_cast<int64_t>(r.free_dofs));
  w.EndObject();
  w.Field("turn_searched", r.turn_searched);
  w.Field("turn_deg", r.turn_deg);
  w.Field("rotation_searched", r.rotation_searched);
  w.Field("rotation_deg", r.rotation_deg);
  w.EndObject();
}

// "segmentation", the regions, the ignored regions and the totals.
void WriteDamage(JsonWriter& w, const ReportContext& c, const PipelineSettings& settings,
                 const PipelineResult& r) {
  w.Key("segmentation");
  w.BeginObject();
  w.Field("noise_sigma_mm", r.noise_sigma_mm);
  w.Field("high_threshold_mm", r.high_threshold_mm);
  w.Field("low_threshold_mm", r.low_threshold_mm);
  w.Field("damaged_points", r.damaged_points);
  w.Field("excess_points", r.excess_points);
  w.Field("outside_alpha_boxes", r.outside_alpha_boxes);
  w.Field("filled_hole_triangles", r.filled_hole_faces);
  w.Field("noise_points", r.noise_points);
  w.Field("refined_regions", r.refined_regions);
  w.Field("scan_regions", r.scan_regions);
  w.EndObject();
  const double density = settings.report.density_g_cm3;
  WriteRegions(w, "regions", r.regions, c.region_files, density);
  WriteRegions(w, "excess_regions", r.excess_regions, c.excess_files, density);
  w.Key("ignored_regions");
  w.BeginArray();
  for (const IgnoredRegion& ig : r.ignored_regions) {
    w.BeginObject();
    w.Field("triangles", ig.triangles);
    w.Field("damaged_points", ig.damaged_points);
    w.Field("max_depth_mm", ig.max_depth_mm);
    w.Field("reason", ig.reason);
    w.EndObject();
  }
  w.EndArray();
  w.Field("total_volume_mm3", r.total_volume_mm3);
  WriteUncertainty(w, "total_volume_uncertainty_mm3", r.total_uncertainty);
  if (density > 0) {
    w.Field("density_g_cm3", density);
    w.Field("total_mass_g", r.total_volume_mm3 * density * 1e-3);
  }
  w.Field("total_excess_volume_mm3", r.total_excess_volume_mm3);
}

// "outputs", "deviation", "timings_s", "substages_s" and "warnings".
void WriteOutputsAndRun(JsonWriter& w, const ReportContext& c, const PipelineResult& r) {
  w.Key("outputs");
  w.BeginArray();
  for (const std::string& f : c.files) w.String(f);
  w.EndArray();
  if (c.deviation) {
    static constexpr const char* kClasses[5] = {"fit", "damaged", "excess", "noise", "outlier"};
    w.Key("deviation");
    w.BeginObject();
    w.Field("file", "deviation.ply");
    w.Field("points", static_cast<uint64_t>(c.deviation->points.size()));
    w.Field("colour_range_mm", c.deviation->range_mm);
    w.Key("classes");
    w.BeginObject();
    for (int k = 0; k < 5; ++k) w.Field(kClasses[k], c.deviation->counts[k]);
    w.EndObject();
    w.EndObject();
  }
  w.Key("timings_s");
  w.BeginObject();
  double total = 0;
  for (const auto& [stage, t] : r.timings_s) {
    w.Field(stage, t);
    total += t;
  }
  w.Field("total", total);
  w.EndObject();
  w.Key("substages_s");
  w.BeginObject();
  for (const auto& [part, t] : r.substage_timings_s) w.Field(part, t);
  w.EndObject();
  w.Key("warnings");
  w.BeginArray();
  for (const std::string& m : c.input_warnings) w.String(m);
  for (const std::string& m : r.warnings) w.String(m);
  w.EndArray();
}

}  // namespace

std::string ReportJson(const ReportContext& c, const PipelineSettings& settings,
                       const PipelineResult& r) {
  JsonWriter w;
  w.BeginObject();
  w.Field("version", kPipelineVersion);
  w.Field("units", "mm");
  w.Field("output_frame", EnumName(settings.output_frame));
  w.Key("inputs");
  w.BeginObject();
  WriteInput(w, "mesh", c.mesh, "triangles");
  WriteInput(w, "scan", c.scan, "points");
  w.EndObject();
  w.Key("settings");
  WriteSettingsJson(settings, &w);
  WritePreprocessAndRegistration(w, settings, r);
  WriteDamage(w, c, settings, r);
  WriteOutputsAndRun(w, c, r);
  w.EndObject();
  return w.str() + "\n";
}

}  // namespace deltavol::pipeline
