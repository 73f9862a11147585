#include "pipeline/repair.h"

#include <chrono>
#include <cstdio>
#include <ctime>

#include "io/threemf.h"
#include "io/writers.h"
#include "pipeline/deviation.h"
#include "pipeline/pictures.h"
#include "pipeline/report_html.h"
#include "spatial/closest_point_index.h"

namespace deltavol::pipeline {
namespace {

// delta.3mf: each region an object to build, each excess region an object of type "other" (not
// built: material to machine off); the regions' values in the Description metadata.
StatusOr<std::string> ThreeMf(const PipelineResult& r) {
  std::vector<io::ThreeMfObject> objects;
  std::string description = "deltavol " + std::string(kPipelineVersion) + " delta volume, mm.";
  char line[256];
  for (const auto* list : {&r.regions, &r.excess_regions}) {
    const bool excess = list == &r.excess_regions;
    for (const RegionResult& g : *list) {
      const std::string name = (excess ? "excess-" : "region-") + std::to_string(g.id);
      objects.push_back({name, &g.volume.shell, !excess});
      std::snprintf(line, sizeof line,
                    " %s: volume_mm3=%.6g max_depth_mm=%.6g area_mm2=%.6g construction=%s;",
                    name.c_str(), g.volume.volume_mm3, g.volume.max_depth_mm, g.volume.area_mm2,
                    g.construction.c_str());
      description += line;
    }
  }
  const std::pair<std::string, std::string> meta[] = {
      {"Title", "delta volume"},
      {"Application", "deltavol " + std::string(kPipelineVersion)},
      {"Description", description}};
  return io::EncodeThreeMf(objects, meta);
}

}  // namespace

uint64_t PreparedMesh::memory_bytes() const {
  return index ? index->stats().bvh_bytes + index->stats().index_bytes : 0;
}

StatusOr<std::shared_ptr<const PreparedMesh>> PrepareMesh(std::string_view data,
                                                          const std::string& name,
                                                          io::MeshFormat format,
                                                          const io::ReadSettings& read,
                                                          const mesh::WeldSettings& weld) {
  auto cancelled = [&] { return read.cancel && read.cancel->cancelled(); };
  DELTAVOL_ASSIGN_OR_RETURN(io::MeshReadResult parsed, io::ParseMesh(data, name, read, format));
  if (cancelled()) return CancelledError("job cancelled");
  DELTAVOL_ASSIGN_OR_RETURN(mesh::WeldResult welded, mesh::WeldMesh(parsed.mesh, weld));
  if (cancelled()) return CancelledError("job cancelled");
  if (welded.mesh.faces.empty()) {
    return InvalidArgumentError(name + ": no valid triangles after welding");
  }
  auto out = std::make_shared<PreparedMesh>();
  out->name = name;
  out->format = parsed.format;
  out->input_faces = welded.input_faces;
  out->warnings = std::move(parsed.warnings);
  spatial::IndexSettings index_settings;
  index_settings.cancel = read.cancel;
  DELTAVOL_ASSIGN_OR_RETURN(
      auto index, spatial::ClosestPointIndex::Build(std::move(welded.mesh), index_settings));
  out->index = std::move(index);
  return std::shared_ptr<const PreparedMesh>(std::move(out));
}

StatusOr<PreparedScan> PrepareScan(std::string_view data, const std::string& name,
                                   io::CloudFormat format, const io::ReadSettings& read) {
  PreparedScan s;
  s.name = name;
  DELTAVOL_ASSIGN_OR_RETURN(s.read, io::ParsePointCloud(data, name, read, format));
  if (s.read.cloud.size() == 0) return InvalidArgumentError(name + ": scan has no points");
  return s;
}

StatusOr<RepairOutput> RunRepair(const PreparedMesh& mesh, const PreparedScan& scan,
                                 const PipelineSettings& settings,
                                 const std::optional<registration::Transform>& initial,
                                 const ProgressFn& progress, const CancelToken* cancel) {
  RepairOutput out;
  DELTAVOL_ASSIGN_OR_RETURN(out.result,
                            Run(*mesh.index, scan.read.cloud, settings, initial, progress, cancel));
  const TriangleMesh& welded = mesh.index->mesh();
  ReportContext ctx;
  ctx.mesh = {mesh.name, mesh.format, mesh.input_faces, welded.faces.size(),
              ComputeAabb(welded.vertices)};
  ctx.scan = {scan.name, scan.read.format, scan.read.cloud.size() + scan.read.skipped_invalid,
              scan.read.cloud.size(), ComputeAabb(scan.read.cloud.points)};
  for (const auto& w : mesh.warnings) ctx.input_warnings.push_back(mesh.name + ": " + w);
  for (const auto& w : scan.read.warnings) ctx.input_warnings.push_back(scan.name + ": " + w);
  out.files.push_back({"delta.stl", io::EncodeStlBinary(MergeShells(out.result))});
  for (const auto& region : out.result.regions) {
    ctx.region_files.push_back("region-" + std::to_string(region.id) + ".stl");
    out.files.push_back({ctx.region_files.back(), io::EncodeStlBinary(region.volume.shell)});
  }
  for (const auto& region : out.result.excess_regions) {
    ctx.excess_files.push_back("excess-" + std::to_string(region.id) + ".stl");
    out.files.push_back({ctx.excess_files.back(), io::EncodeStlBinary(region.volume.shell)});
  }
  if (settings.outputs.threemf) {  // written also without regions: a model with no objects
    DELTAVOL_ASSIGN_OR_RETURN(std::string bytes, ThreeMf(out.result));
    out.files.push_back({"delta.3mf", std::move(bytes)});
  }
  DeviationCloud deviation;
  if (settings.outputs.deviation_ply || settings.outputs.html) {
    DELTAVOL_ASSIGN_OR_RETURN(
        deviation, ComputeDeviation(*mesh.index, scan.read.cloud, out.result, settings, cancel));
    ctx.deviation = &deviation;
  }
  if (settings.outputs.deviation_ply) {
    const bool scan_frame = settings.output_frame == PipelineSettings::OutputFrame::kScan;
    out.files.push_back(
        {"deviation.ply", EncodeDeviationPly(deviation, scan_frame ? "scan" : "mesh")});
  }
  std::vector<HtmlPicture> pictures;
  if (settings.outputs.html) {
    DELTAVOL_ASSIGN_OR_RETURN(pictures,
                              RenderPictures(*mesh.index, out.result, settings, deviation, cancel));
    for (const HtmlPicture& p : pictures) out.files.push_back({p.file, p.png});
  }
  for (const auto& f : out.files) ctx.files.push_back(f.name);
  if (settings.outputs.html) ctx.files.push_back("report.html");
  ctx.files.push_back("report.json");
  out.report_json = ReportJson(ctx, settings, out.result);
  if (settings.outputs.html) {
    const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
    std::tm utc{};
    gmtime_r(&now, &utc);
    char when[32];
    std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", &utc);
    out.files.push_back(
        {"report.html", ReportHtml(ctx, settings, out.result, deviation, pictures, when)});
  }
  return out;
}

}  // namespace deltavol::pipeline
