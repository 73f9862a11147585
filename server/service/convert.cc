#include "service/convert.h"

#include "common/json_writer.h"
#include "digest/digest.h"
#include "pipeline/settings_json.h"

namespace deltavol::server {
namespace {

using EngineMethod = pipeline::PipelineSettings::Registration::Method;
using EngineTarget = registration::IcpSettings::Target;
using EngineOffset = offset::OffsetSettings::Method;
using EngineConstruction = pipeline::PipelineSettings::Construction::Mode;
using EngineFrame = pipeline::PipelineSettings::OutputFrame;

// Copies an optional proto field into the engine value when it is set.
template <typename T, typename P>
void In(bool has, P value, T* out) {
  if (has) *out = static_cast<T>(value);
}

Status BadEnum(const char* key, int value) {
  return InvalidArgumentError(std::string("settings: ") + key + ": unknown value " +
                              std::to_string(value));
}

}  // namespace

StatusOr<pipeline::PipelineSettings> SettingsFromProto(const v1::PipelineSettings& p) {
  pipeline::PipelineSettings s;
  In(p.weld().has_relative_tolerance(), p.weld().relative_tolerance(), &s.weld.relative_tolerance);

  const auto& o = p.outliers();
  In(o.has_enabled(), o.enabled(), &s.outliers.enabled);
  In(o.has_radius_mm(), o.radius_mm(), &s.outliers.radius_mm);
  In(o.has_spacing_factor(), o.spacing_factor(), &s.outliers.spacing_factor);
  In(o.has_min_neighbors(), o.min_neighbors(), &s.outliers.min_neighbors);
  In(o.has_keep_scan_lines(), o.keep_scan_lines(), &s.outliers.keep_scan_lines);

  const auto& so = p.statistical_outliers();
  In(so.has_enabled(), so.enabled(), &s.statistical_outliers.enabled);
  In(so.has_k(), so.k(), &s.statistical_outliers.k);
  In(so.has_std_ratio(), so.std_ratio(), &s.statistical_outliers.std_ratio);

  In(p.registration().has_enabled(), p.registration().enabled(), &s.registration.enabled);
  switch (p.registration().method()) {
    case v1::REGISTRATION_METHOD_UNSPECIFIED:
      break;
    case v1::ROBUST:
      s.registration.method = EngineMethod::kRobust;
      break;
    case v1::PAPER_ICP:
      s.registration.method = EngineMethod::kPaperIcp;
      break;
    default:
      return BadEnum("registration.method", p.registration().method());
  }

  const auto& icp = p.icp();
  switch (icp.target()) {
    case v1::ICP_TARGET_UNSPECIFIED:
      break;
    case v1::MESH_SURFACE:
      s.icp.target = EngineTarget::kMeshSurface;
      break;
    case v1::MESH_SAMPLES:
      s.icp.target = EngineTarget::kMeshSamples;
      break;
    default:
      return BadEnum("icp.target", icp.target());
  }
  In(icp.has_samples(), icp.samples(), &s.icp.samples);
  In(icp.has_max_points(), icp.max_points(), &s.icp.max_points);
  In(icp.has_max_iterations(), icp.max_iterations(), &s.icp.max_iterations);
  In(icp.has_relative_tolerance(), icp.relative_tolerance(), &s.icp.relative_tolerance);
  In(icp.has_trim_fraction(), icp.trim_fraction(), &s.icp.trim_fraction);

  const auto& r = p.robust_registration();
  auto& er = s.robust_registration;
  In(r.has_global(), r.global(), &er.global);
  In(r.has_voxel_mm(), r.voxel_mm(), &er.voxel_mm);
  In(r.has_coarse_points(), r.coarse_points(), &er.coarse_points);
  In(r.has_coarse_iterations(), r.coarse_iterations(), &er.coarse_iterations);
  In(r.has_max_points(), r.max_points(), &er.max_points);
  In(r.has_max_iterations(), r.max_iterations(), &er.max_iterations);
  In(r.has_final_iterations(), r.final_iterations(), &er.final_iterations);
  In(r.has_tolerance_mm(), r.tolerance_mm(), &er.tolerance_mm);
  In(r.has_tukey_c(), r.tukey_c(), &er.tukey_c);
  In(r.has_min_sigma_mm(), r.min_sigma_mm(), &er.min_sigma_mm);
  In(r.has_inlier_distance_mm(), r.inlier_distance_mm(), &er.inlier_distance_mm);
  In(r.has_min_inlier_fraction(), r.min_inlier_fraction(), &er.min_inlier_fraction);
  In(r.has_turn_step_deg(), r.turn_step_deg(), &er.turn_step_deg);
  In(r.has_turn_points(), r.turn_points(), &er.turn_points);
  In(r.has_final_points(), r.final_points(), &er.final_points);

  const auto& d = p.damage();
  In(d.has_threshold_mm(), d.threshold_mm(), &s.damage.threshold_mm);
  In(d.has_low_fraction(), d.low_fraction(), &s.damage.low_fraction);
  In(d.has_high_sigmas(), d.high_sigmas(), &s.damage.high_sigmas);
  In(d.has_low_sigmas(), d.low_sigmas(), &s.damage.low_sigmas);
  In(d.has_min_threshold_mm(), d.min_threshold_mm(), &s.damage.min_threshold_mm);
  In(d.has_alpha(), d.alpha(), &s.damage.alpha);
  In(d.has_min_region_points(), d.min_region_points(), &s.damage.min_region_points);
  In(d.has_fill_holes(), d.fill_holes(), &s.damage.fill_holes);
  In(d.has_dilate(), d.dilate(), &s.damage.dilate);
  In(d.has_cluster_spacings(), d.cluster_spacings(), &s.damage.cluster_spacings);

  const auto& rf = p.refine();
  In(rf.has_enabled(), rf.enabled(), &s.refine.enabled);
  In(rf.has_min_internal_nodes(), rf.min_internal_nodes(), &s.refine.min_internal_nodes);
  In(rf.has_edge_factor(), rf.edge_factor(), &s.refine.edge_factor);
  In(rf.has_max_triangles(), rf.max_triangles(), &s.refine.max_triangles);
  In(rf.has_long_edges(), rf.long_edges(), &s.refine.long_edges);

  const auto& off = p.offset();
  switch (off.method()) {
    case v1::OFFSET_METHOD_UNSPECIFIED:
      break;
    case v1::LEAST_SQUARES:
      s.offset.method = EngineOffset::kLeastSquares;
      break;
    case v1::PAPER:
      s.offset.method = EngineOffset::kPaper;
      break;
    default:
      return BadEnum("offset.method", off.method());
  }
  In(off.has_smoothness(), off.smoothness(), &s.offset.smoothness);
  In(off.has_max_iterations(), off.max_iterations(), &s.offset.max_iterations);
  In(off.has_tolerance_mm(), off.tolerance_mm(), &s.offset.tolerance_mm);
  In(off.has_sharp_edge_deg(), off.sharp_edge_deg(), &s.offset.sharp_edge_deg);
  In(off.has_significance_sigmas(), off.significance_sigmas(), &s.offset.significance_sigmas);

  In(p.excess().has_enabled(), p.excess().enabled(), &s.excess.enabled);
  In(p.volume().has_flatten_boundary(), p.volume().flatten_boundary(), &s.volume.flatten_boundary);
  In(p.volume().has_check_self_intersections(), p.volume().check_self_intersections(),
     &s.volume.check_self_intersections);
  In(p.volume().has_clip_at_surface(), p.volume().clip_at_surface(), &s.volume.clip_at_surface);

  const auto& con = p.construction();
  switch (con.mode()) {
    case v1::ConstructionSettings::MODE_UNSPECIFIED:
      break;
    case v1::ConstructionSettings::AUTO:
      s.construction.mode = EngineConstruction::kAuto;
      break;
    case v1::ConstructionSettings::OFFSET:
      s.construction.mode = EngineConstruction::kOffset;
      break;
    case v1::ConstructionSettings::SCAN:
      s.construction.mode = EngineConstruction::kScan;
      break;
    default:
      return BadEnum("construction.mode", con.mode());
  }
  In(con.has_misfit_sigmas(), con.misfit_sigmas(), &s.construction.misfit_sigmas);
  In(con.has_max_misfit_fraction(), con.max_misfit_fraction(), &s.construction.max_misfit_fraction);
  In(con.has_wall_deg(), con.wall_deg(), &s.construction.wall_deg);
  In(con.has_max_wall_share(), con.max_wall_share(), &s.construction.max_wall_share);
  In(con.has_max_steep_point_share(), con.max_steep_point_share(),
     &s.construction.max_steep_point_share);
  const auto& sc = p.scan();
  In(sc.has_voxel_factor(), sc.voxel_factor(), &s.scan.voxel_factor);
  In(sc.has_min_voxel_mm(), sc.min_voxel_mm(), &s.scan.min_voxel_mm);
  In(sc.has_depth_steps(), sc.depth_steps(), &s.scan.depth_steps);
  In(sc.has_max_grid_nodes(), sc.max_grid_nodes(), &s.scan.max_grid_nodes);
  In(sc.has_kernel_factor(), sc.kernel_factor(), &s.scan.kernel_factor);
  In(sc.has_normal_factor(), sc.normal_factor(), &s.scan.normal_factor);
  In(sc.has_snap_sigmas(), sc.snap_sigmas(), &s.scan.snap_sigmas);
  In(sc.has_unseen_factor(), sc.unseen_factor(), &s.scan.unseen_factor);
  In(sc.has_min_points(), sc.min_points(), &s.scan.min_points);
  In(sc.has_min_seed_points(), sc.min_seed_points(), &s.scan.min_seed_points);

  s.outputs.threemf = p.outputs().threemf();
  s.outputs.deviation_ply = p.outputs().deviation_ply();
  s.outputs.html = p.outputs().html();
  s.report.density_g_cm3 = p.report().density_g_cm3();
  switch (p.output_frame()) {
    case v1::OUTPUT_FRAME_UNSPECIFIED:
      break;
    case v1::MESH:
      s.output_frame = EngineFrame::kMesh;
      break;
    case v1::SCAN:
      s.output_frame = EngineFrame::kScan;
      break;
    default:
      return BadEnum("output_frame", p.output_frame());
  }
  In(p.has_threads(), p.threads(), &s.threads);
  DELTAVOL_RETURN_IF_ERROR(pipeline::ValidateSettings(s));
  return s;
}

v1::PipelineSettings SettingsToProto(const pipeline::PipelineSettings& s) {
  v1::PipelineSettings p;
  p.mutable_weld()->set_relative_tolerance(s.weld.relative_tolerance);

  auto* o = p.mutable_outliers();
  o->set_enabled(s.outliers.enabled);
  o->set_radius_mm(s.outliers.radius_mm);
  o->set_spacing_factor(s.outliers.spacing_factor);
  o->set_min_neighbors(s.outliers.min_neighbors);
  o->set_keep_scan_lines(s.outliers.keep_scan_lines);

  auto* so = p.mutable_statistical_outliers();
  so->set_enabled(s.statistical_outliers.enabled);
  so->set_k(s.statistical_outliers.k);
  so->set_std_ratio(s.statistical_outliers.std_ratio);

  p.mutable_registration()->set_enabled(s.registration.enabled);
  p.mutable_registration()->set_method(
      s.registration.method == EngineMethod::kPaperIcp ? v1::PAPER_ICP : v1::ROBUST);

  auto* icp = p.mutable_icp();
  icp->set_target(s.icp.target == EngineTarget::kMeshSamples ? v1::MESH_SAMPLES : v1::MESH_SURFACE);
  icp->set_samples(s.icp.samples);
  icp->set_max_points(s.icp.max_points);
  icp->set_max_iterations(s.icp.max_iterations);
  icp->set_relative_tolerance(s.icp.relative_tolerance);
  icp->set_trim_fraction(s.icp.trim_fraction);

  const auto& er = s.robust_registration;
  auto* r = p.mutable_robust_registration();
  r->set_global(er.global);
  r->set_voxel_mm(er.voxel_mm);
  r->set_coarse_points(er.coarse_points);
  r->set_coarse_iterations(er.coarse_iterations);
  r->set_max_points(er.max_points);
  r->set_max_iterations(er.max_iterations);
  r->set_final_iterations(er.final_iterations);
  r->set_tolerance_mm(er.tolerance_mm);
  r->set_tukey_c(er.tukey_c);
  r->set_min_sigma_mm(er.min_sigma_mm);
  r->set_inlier_distance_mm(er.inlier_distance_mm);
  r->set_min_inlier_fraction(er.min_inlier_fraction);
  r->set_turn_step_deg(er.turn_step_deg);
  r->set_turn_points(er.turn_points);
  r->set_final_points(er.final_points);

  auto* d = p.mutable_damage();
  d->set_threshold_mm(s.damage.threshold_mm);
  d->set_low_fraction(s.damage.low_fraction);
  d->set_high_sigmas(s.damage.high_sigmas);
  d->set_low_sigmas(s.damage.low_sigmas);
  d->set_min_threshold_mm(s.damage.min_threshold_mm);
  d->set_alpha(s.damage.alpha);
  d->set_min_region_points(s.damage.min_region_points);
  d->set_fill_holes(s.damage.fill_holes);
  d->set_dilate(s.damage.dilate);
  d->set_cluster_spacings(s.damage.cluster_spacings);

  auto* rf = p.mutable_refine();
  rf->set_enabled(s.refine.enabled);
  rf->set_min_internal_nodes(s.refine.min_internal_nodes);
  rf->set_edge_factor(s.refine.edge_factor);
  rf->set_max_triangles(s.refine.max_triangles);
  rf->set_long_edges(s.refine.long_edges);

  auto* off = p.mutable_offset();
  off->set_method(s.offset.method == EngineOffset::kPaper ? v1::PAPER : v1::LEAST_SQUARES);
  off->set_smoothness(s.offset.smoothness);
  off->set_max_iterations(s.offset.max_iterations);
  off->set_tolerance_mm(s.offset.tolerance_mm);
  off->set_sharp_edge_deg(s.offset.sharp_edge_deg);
  off->set_significance_sigmas(s.offset.significance_sigmas);

  p.mutable_excess()->set_enabled(s.excess.enabled);
  p.mutable_volume()->set_flatten_boundary(s.volume.flatten_boundary);
  p.mutable_volume()->set_check_self_intersections(s.volume.check_self_intersections);
  p.mutable_volume()->set_clip_at_surface(s.volume.clip_at_surface);
  auto* con = p.mutable_construction();
  con->set_mode(s.construction.mode == EngineConstruction::kScan ? v1::ConstructionSettings::SCAN
                : s.construction.mode == EngineConstruction::kOffset
                    ? v1::ConstructionSettings::OFFSET
                    : v1::ConstructionSettings::AUTO);
  con->set_misfit_sigmas(s.construction.misfit_sigmas);
  con->set_max_misfit_fraction(s.construction.max_misfit_fraction);
  con->set_wall_deg(s.construction.wall_deg);
  con->set_max_wall_share(s.construction.max_wall_share);
  con->set_max_steep_point_share(s.construction.max_steep_point_share);
  auto* sc = p.mutable_scan();
  sc->set_voxel_factor(s.scan.voxel_factor);
  sc->set_min_voxel_mm(s.scan.min_voxel_mm);
  sc->set_depth_steps(s.scan.depth_steps);
  sc->set_max_grid_nodes(s.scan.max_grid_nodes);
  sc->set_kernel_factor(s.scan.kernel_factor);
  sc->set_normal_factor(s.scan.normal_factor);
  sc->set_snap_sigmas(s.scan.snap_sigmas);
  sc->set_unseen_factor(s.scan.unseen_factor);
  sc->set_min_points(s.scan.min_points);
  sc->set_min_seed_points(s.scan.min_seed_points);
  p.set_output_frame(s.output_frame == EngineFrame::kScan ? v1::SCAN : v1::MESH);
  p.mutable_outputs()->set_threemf(s.outputs.threemf);
  p.mutable_outputs()->set_deviation_ply(s.outputs.deviation_ply);
  p.mutable_outputs()->set_html(s.outputs.html);
  p.mutable_report()->set_density_g_cm3(s.report.density_g_cm3);
  p.set_threads(s.threads);
  return p;
}

grpc::Status ToGrpc(const Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), status.message());
}

std::string CacheKey(const v1::SubmitRequest& request, const pipeline::PipelineSettings& settings) {
  pipeline::PipelineSettings s = settings;
  s.threads = 0;
  JsonWriter w;
  w.BeginObject();
  w.Field("pipeline_version", pipeline::kPipelineVersion);
  w.Field("mesh", digest::ToString(request.mesh()));
  w.Field("scan", digest::ToString(request.scan()));
  w.Field("mesh_name", request.mesh_name());
  w.Field("scan_name", request.scan_name());
  w.Field("mesh_format", request.mesh_format());
  w.Field("scan_format", request.scan_format());
  w.DoubleArray("initial_transform", request.initial_transform().data(),
                request.initial_transform().size());
  w.Key("settings");
  pipeline::WriteSettingsJson(s, &w);
  w.EndObject();
  return digest::Sha256Hex(w.str());
}

StatusOr<io::MeshFormat> MeshFormatOf(const v1::SubmitRequest& request) {
  if (request.mesh_format().empty()) return io::MeshFormat::kAuto;
  return io::MeshFormatFromName(request.mesh_format());
}

StatusOr<io::CloudFormat> ScanFormatOf(const v1::SubmitRequest& request) {
  if (request.scan_format().empty()) return io::CloudFormat::kAuto;
  return io::CloudFormatFromName(request.scan_format());
}

StatusOr<std::optional<registration::Transform>> InitialTransformOf(
    const v1::SubmitRequest& request) {
  const auto& v = request.initial_transform();
  if (v.empty()) return std::optional<registration::Transform>();
  if (v.size() != 16) {
    return InvalidArgumentError("initial_transform needs 16 numbers (row-major 4x4), got " +
                                std::to_string(v.size()));
  }
  registration::Transform T;
  for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = v[i];
  if (Status st = registration::ValidateRigid(T); !st.ok()) {
    return InvalidArgumentError("initial_transform is " + st.message());
  }
  return std::optional<registration::Transform>(T);
}

void ResultToProto(const pipeline::JobOutput& output, v1::JobResult* result) {
  const pipeline::PipelineResult& r = output.result;
  result->set_report_json(output.report_json);
  result->set_total_volume_mm3(r.total_volume_mm3);
  result->set_regions(static_cast<int32_t>(r.regions.size()));
  result->set_total_excess_volume_mm3(r.total_excess_volume_mm3);
  result->set_excess_regions(static_cast<int32_t>(r.excess_regions.size()));
  result->set_registration_rms_mm(r.registration.rms_mm);
  for (const std::string& w : r.warnings) result->add_warnings(w);
}

}  // namespace deltavol::server
