#include "pipeline/job.h"

#include "io/writers.h"
#include "spatial/closest_point_index.h"

namespace deltavol::pipeline {

uint64_t PreparedMesh::memory_bytes() const {
  return index ? index->stats().bvh_bytes + index->stats().index_bytes : 0;
}

StatusOr<std::shared_ptr<const PreparedMesh>> PrepareMesh(std::string_view data,
                                                          const std::string& name,
                                                          io::MeshFormat format,
                                                          const io::ReadSettings& read,
                                                          const mesh::WeldSettings& weld) {
  DELTAVOL_ASSIGN_OR_RETURN(io::MeshReadResult parsed, io::ParseMesh(data, name, read, format));
  DELTAVOL_ASSIGN_OR_RETURN(mesh::WeldResult welded, mesh::WeldMesh(parsed.mesh, weld));
  if (welded.mesh.faces.empty()) {
    return InvalidArgumentError(name + ": no valid triangles after welding");
  }
  auto out = std::make_shared<PreparedMesh>();
  out->name = name;
  out->format = parsed.format;
  out->input_faces = welded.input_faces;
  out->warnings = std::move(parsed.warnings);
  DELTAVOL_ASSIGN_OR_RETURN(auto index, spatial::ClosestPointIndex::Build(std::move(welded.mesh)));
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

StatusOr<JobOutput> RunJob(const PreparedMesh& mesh, const PreparedScan& scan,
                           const PipelineSettings& settings,
                           const std::optional<registration::Transform>& initial,
                           const ProgressFn& progress, const CancelToken* cancel) {
  JobOutput out;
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
  out.report_json = ReportJson(ctx, settings, out.result);
  return out;
}

}  // namespace deltavol::pipeline
