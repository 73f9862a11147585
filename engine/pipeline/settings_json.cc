#include "pipeline/settings_json.h"

#include <cmath>
#include <functional>
#include <set>

namespace deltavol::pipeline {
namespace {

using Target = registration::IcpSettings::Target;
using Method = PipelineSettings::Registration::Method;
using Frame = PipelineSettings::OutputFrame;
using OffsetMethod = offset::OffsetSettings::Method;
using ConstructionMode = PipelineSettings::Construction::Mode;

// Calls v.Section(name, body) for each stage and v.Field(name, ref) for each setting.
template <typename V>
void Visit(PipelineSettings& s, V& v) {
  v.Section("weld", [&] { v.Field("relative_tolerance", s.weld.relative_tolerance); });
  v.Section("outliers", [&] {
    v.Field("enabled", s.outliers.enabled);
    v.Field("radius_mm", s.outliers.radius_mm);
    v.Field("spacing_factor", s.outliers.spacing_factor);
    v.Field("min_neighbors", s.outliers.min_neighbors);
    v.Field("keep_scan_lines", s.outliers.keep_scan_lines);
  });
  v.Section("statistical_outliers", [&] {
    v.Field("enabled", s.statistical_outliers.enabled);
    v.Field("k", s.statistical_outliers.k);
    v.Field("std_ratio", s.statistical_outliers.std_ratio);
  });
  v.Section("registration", [&] {
    v.Field("enabled", s.registration.enabled);
    v.Field("method", s.registration.method);
  });
  v.Section("icp", [&] {
    v.Field("target", s.icp.target);
    v.Field("samples", s.icp.samples);
    v.Field("max_points", s.icp.max_points);
    v.Field("max_iterations", s.icp.max_iterations);
    v.Field("relative_tolerance", s.icp.relative_tolerance);
    v.Field("trim_fraction", s.icp.trim_fraction);
  });
  v.Section("robust_registration", [&] {
    auto& r = s.robust_registration;
    v.Field("global", r.global);
    v.Field("voxel_mm", r.voxel_mm);
    v.Field("coarse_points", r.coarse_points);
    v.Field("coarse_iterations", r.coarse_iterations);
    v.Field("max_points", r.max_points);
    v.Field("max_iterations", r.max_iterations);
    v.Field("final_iterations", r.final_iterations);
    v.Field("tolerance_mm", r.tolerance_mm);
    v.Field("tukey_c", r.tukey_c);
    v.Field("min_sigma_mm", r.min_sigma_mm);
    v.Field("inlier_distance_mm", r.inlier_distance_mm);
    v.Field("min_inlier_fraction", r.min_inlier_fraction);
    v.Field("turn_step_deg", r.turn_step_deg);
    v.Field("turn_points", r.turn_points);
    v.Field("final_points", r.final_points);
  });
  v.Section("damage", [&] {
    v.Field("threshold_mm", s.damage.threshold_mm);
    v.Field("low_fraction", s.damage.low_fraction);
    v.Field("high_sigmas", s.damage.high_sigmas);
    v.Field("low_sigmas", s.damage.low_sigmas);
    v.Field("min_threshold_mm", s.damage.min_threshold_mm);
    v.Field("alpha", s.damage.alpha);
    v.Field("min_region_points", s.damage.min_region_points);
    v.Field("fill_holes", s.damage.fill_holes);
    v.Field("dilate", s.damage.dilate);
    v.Field("cluster_spacings", s.damage.cluster_spacings);
  });
  v.Section("refine", [&] {
    v.Field("enabled", s.refine.enabled);
    v.Field("min_internal_nodes", s.refine.min_internal_nodes);
    v.Field("edge_factor", s.refine.edge_factor);
    v.Field("max_triangles", s.refine.max_triangles);
    v.Field("long_edges", s.refine.long_edges);
  });
  v.Section("offset", [&] {
    v.Field("method", s.offset.method);
    v.Field("smoothness", s.offset.smoothness);
    v.Field("max_iterations", s.offset.max_iterations);
    v.Field("tolerance_mm", s.offset.tolerance_mm);
    v.Field("sharp_edge_deg", s.offset.sharp_edge_deg);
    v.Field("significance_sigmas", s.offset.significance_sigmas);
  });
  v.Section("excess", [&] { v.Field("enabled", s.excess.enabled); });
  v.Section("volume", [&] {
    v.Field("flatten_boundary", s.volume.flatten_boundary);
    v.Field("clip_at_surface", s.volume.clip_at_surface);
    v.Field("check_self_intersections", s.volume.check_self_intersections);
  });
  v.Section("construction", [&] {
    v.Field("mode", s.construction.mode);
    v.Field("misfit_sigmas", s.construction.misfit_sigmas);
    v.Field("max_misfit_fraction", s.construction.max_misfit_fraction);
    v.Field("wall_deg", s.construction.wall_deg);
    v.Field("max_wall_share", s.construction.max_wall_share);
    v.Field("max_steep_point_share", s.construction.max_steep_point_share);
  });
  v.Section("scan", [&] {
    v.Field("voxel_factor", s.scan.voxel_factor);
    v.Field("min_voxel_mm", s.scan.min_voxel_mm);
    v.Field("depth_steps", s.scan.depth_steps);
    v.Field("max_grid_nodes", s.scan.max_grid_nodes);
    v.Field("kernel_factor", s.scan.kernel_factor);
    v.Field("normal_factor", s.scan.normal_factor);
    v.Field("snap_sigmas", s.scan.snap_sigmas);
    v.Field("unseen_factor", s.scan.unseen_factor);
    v.Field("min_points", s.scan.min_points);
    v.Field("min_seed_points", s.scan.min_seed_points);
  });
  v.Section("outputs", [&] {
    v.Field("threemf", s.outputs.threemf);
    v.Field("deviation_ply", s.outputs.deviation_ply);
    v.Field("html", s.outputs.html);
  });
  v.Section("report", [&] { v.Field("density_g_cm3", s.report.density_g_cm3); });
  v.Top("output_frame", s.output_frame);
  v.Top("threads", s.threads);
}

const char* TargetName(Target t) {
  return t == Target::kMeshSamples ? "mesh_samples" : "mesh_surface";
}

struct Writer {
  JsonWriter* w;
  void Section(const char* name, const std::function<void()>& body) {
    w->Key(name);
    w->BeginObject();
    body();
    w->EndObject();
  }
  void Field(const char* name, bool& v) { w->Field(name, v); }
  void Field(const char* name, double& v) { w->Field(name, v); }
  void Field(const char* name, int& v) { w->Field(name, static_cast<int64_t>(v)); }
  void Field(const char* name, uint64_t& v) { w->Field(name, v); }
  void Field(const char* name, Target& v) { w->Field(name, TargetName(v)); }
  void Field(const char* name, Method& v) {
    w->Field(name, v == Method::kPaperIcp ? "paper_icp" : "robust");
  }
  void Field(const char* name, Frame& v) { w->Field(name, v == Frame::kScan ? "scan" : "mesh"); }
  void Field(const char* name, OffsetMethod& v) {
    w->Field(name, v == OffsetMethod::kPaper ? "paper" : "least_squares");
  }
  void Field(const char* name, ConstructionMode& v) { w->Field(name, ConstructionName(v)); }
  template <typename T>
  void Top(const char* name, T& v) {
    Field(name, v);
  }
};

struct Reader {
  const JsonValue* section = nullptr;
  std::string prefix;
  std::set<std::string> known;      // keys of the current section
  std::set<std::string> top_known;  // sections and top-level keys
  Status status;
  const JsonValue* root;

  void Fail(const std::string& key, const std::string& what) {
    if (status.ok()) status = InvalidArgumentError("settings: " + prefix + key + ": " + what);
  }
  void CheckUnknown(const JsonValue& obj) {
    for (const auto& [k, v] : obj.members()) {
      if (!known.count(k)) Fail(k, "unknown setting");
    }
  }
  void Section(const char* name, const std::function<void()>& body) {
    top_known.insert(name);
    const JsonValue* s = root->Find(name);
    if (!s) return;
    if (!s->is_object()) {
      Fail(name, "must be an object");
      return;
    }
    section = s;
    prefix = std::string(name) + ".";
    known.clear();
    body();
    CheckUnknown(*s);
    prefix.clear();
    section = nullptr;
  }
  const JsonValue* Get(const char* name) {
    known.insert(name);
    return section ? section->Find(name) : nullptr;
  }
  void Field(const char* name, bool& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    if (!v->is_bool()) return Fail(name, "must be true or false");
    out = v->as_bool();
  }
  void Field(const char* name, double& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    if (!v->is_number()) return Fail(name, "must be a number");
    out = v->as_number();
  }
  void Field(const char* name, int& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    const double d = v->is_number() ? v->as_number() : NAN;
    if (!(d == std::floor(d) && std::abs(d) < 2e9)) return Fail(name, "must be an integer");
    out = static_cast<int>(d);
  }
  void Field(const char* name, uint64_t& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    const double d = v->is_number() ? v->as_number() : NAN;
    if (!(d == std::floor(d) && d >= 0 && d < 9e15))
      return Fail(name, "must be a non-negative integer");
    out = static_cast<uint64_t>(d);
  }
  void Field(const char* name, Target& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    if (v->is_string() && v->as_string() == "mesh_surface")
      out = Target::kMeshSurface;
    else if (v->is_string() && v->as_string() == "mesh_samples")
      out = Target::kMeshSamples;
    else
      Fail(name, "must be \"mesh_surface\" or \"mesh_samples\"");
  }
  void Field(const char* name, Method& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    if (v->is_string() && v->as_string() == "robust")
      out = Method::kRobust;
    else if (v->is_string() && v->as_string() == "paper_icp")
      out = Method::kPaperIcp;
    else
      Fail(name, "must be \"robust\" or \"paper_icp\"");
  }
  void Field(const char* name, OffsetMethod& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    if (v->is_string() && v->as_string() == "paper")
      out = OffsetMethod::kPaper;
    else if (v->is_string() && v->as_string() == "least_squares")
      out = OffsetMethod::kLeastSquares;
    else
      Fail(name, "must be \"least_squares\" or \"paper\"");
  }
  void Field(const char* name, ConstructionMode& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    const auto m = v->is_string() ? ConstructionFromName(v->as_string()) : std::nullopt;
    if (!m) return Fail(name, "must be \"auto\", \"offset\" or \"scan\"");
    out = *m;
  }
  void Field(const char* name, Frame& out) {
    const JsonValue* v = Get(name);
    if (!v) return;
    if (v->is_string() && v->as_string() == "mesh")
      out = Frame::kMesh;
    else if (v->is_string() && v->as_string() == "scan")
      out = Frame::kScan;
    else
      Fail(name, "must be \"mesh\" or \"scan\"");
  }
  template <typename T>
  void Top(const char* name, T& out) {
    top_known.insert(name);
    const JsonValue* saved = section;
    section = root;
    Field(name, out);
    section = saved;
  }
};

}  // namespace

const char* ConstructionName(PipelineSettings::Construction::Mode m) {
  switch (m) {
    case ConstructionMode::kOffset:
      return "offset";
    case ConstructionMode::kScan:
      return "scan";
    case ConstructionMode::kAuto:
      break;
  }
  return "auto";
}

std::optional<PipelineSettings::Construction::Mode> ConstructionFromName(std::string_view name) {
  if (name == "auto") return ConstructionMode::kAuto;
  if (name == "offset") return ConstructionMode::kOffset;
  if (name == "scan") return ConstructionMode::kScan;
  return std::nullopt;
}

void WriteSettingsJson(const PipelineSettings& settings, JsonWriter* w) {
  PipelineSettings copy = settings;
  Writer writer{w};
  w->BeginObject();
  Visit(copy, writer);
  w->EndObject();
}

Status ReadSettingsJson(const JsonValue& json, PipelineSettings* settings) {
  if (!json.is_object()) return InvalidArgumentError("settings: the document must be an object");
  PipelineSettings s = *settings;
  Reader reader;
  reader.root = &json;
  Visit(s, reader);
  if (!reader.status.ok()) return reader.status;
  for (const auto& [k, v] : json.members()) {
    if (!reader.top_known.count(k))
      return InvalidArgumentError("settings: " + k + ": unknown setting");
  }
  *settings = s;
  return OkStatus();
}

Status ReadSettingsJson(std::string_view text, PipelineSettings* settings) {
  DELTAVOL_ASSIGN_OR_RETURN(JsonValue json, ParseJson(text));
  return ReadSettingsJson(json, settings);
}

}  // namespace deltavol::pipeline
