#include "service/executor.h"

#include <tbb/task_arena.h>

#include <cstdio>

#include "common/log.h"
#include "common/metrics.h"
#include "digest/digest.h"
#include "service/convert.h"
#include "spatial/closest_point_index.h"

namespace deltavol::server {
namespace {

std::string NameOr(const std::string& name, const v1::Digest& d) {
  return name.empty() ? "blob:" + digest::ToString(d) : name;
}

// Key of a prepared mesh: everything PrepareMesh depends on.
std::string MeshKey(const v1::SubmitRequest& r, const pipeline::PipelineSettings& s) {
  char weld[32];
  std::snprintf(weld, sizeof(weld), "%.17g", s.weld.relative_tolerance);
  return digest::ToString(r.mesh()) + "|" + r.mesh_name() + "|" + r.mesh_format() + "|" + weld;
}

}  // namespace

Status JobExecutor::Run(const v1::Job& job, const pipeline::PipelineSettings& settings,
                        io::MeshFormat mesh_format, io::CloudFormat scan_format,
                        const std::optional<registration::Transform>& initial,
                        const CancelToken& cancel, const ProgressFn& progress, v1::Job* out) {
  const v1::SubmitRequest& req = job.request();
  if (progress) progress("loading", 0.0);
  // Reading stops within a fraction of a second of a cancel, drain or time limit.
  io::ReadSettings read = options_.read;
  read.cancel = &cancel;
  bool hit = false;
  DELTAVOL_ASSIGN_OR_RETURN(
      MeshCache::Mesh mesh,
      meshes_->GetOrBuild(
          MeshKey(req, settings),
          [&]() -> StatusOr<MeshCache::Mesh> {
            DELTAVOL_ASSIGN_OR_RETURN(std::string bytes, blobs_->ReadAll(req.mesh()));
            return pipeline::PrepareMesh(bytes, NameOr(req.mesh_name(), req.mesh()), mesh_format,
                                         read, settings.weld);
          },
          &hit, &cancel));
  out->set_mesh_cache_hit(hit);
  Metrics::Get().BvhCache(hit, meshes_->stats().bytes);
  Logger("executor")
      ->info("job {}: reference mesh {} ({} triangles{})", job.id(), mesh->name,
             mesh->index->mesh().faces.size(), hit ? ", BVH from cache" : "");
  if (cancel.cancelled()) return CancelledError("job cancelled");
  pipeline::PreparedScan scan;
  {
    DELTAVOL_ASSIGN_OR_RETURN(std::string bytes, blobs_->ReadAll(req.scan()));
    DELTAVOL_ASSIGN_OR_RETURN(
        scan, pipeline::PrepareScan(bytes, NameOr(req.scan_name(), req.scan()), scan_format, read));
  }
  DELTAVOL_ASSIGN_OR_RETURN(pipeline::RepairOutput output,
                            pipeline::RunRepair(*mesh, scan, settings, initial, progress, &cancel));
  for (const auto& [stage, seconds] : output.result.timings_s) {
    if (stage != "total") Metrics::Get().StageSeconds(stage, seconds);
  }
  v1::JobResult* result = out->mutable_result();
  result->Clear();
  ResultToProto(output, result);
  output.files.push_back({"report.json", output.report_json});
  for (const pipeline::OutputFile& f : output.files) {
    DELTAVOL_ASSIGN_OR_RETURN(v1::Digest d, blobs_->Put(f.bytes));
    auto* o = result->add_outputs();
    o->set_name(f.name);
    *o->mutable_digest() = std::move(d);
  }
  return OkStatus();
}

Status JobExecutor::Execute(const v1::Job& job, const CancelToken& cancel,
                            const ProgressFn& progress, v1::Job* out) {
  const v1::SubmitRequest& req = job.request();
  DELTAVOL_ASSIGN_OR_RETURN(pipeline::PipelineSettings settings, SettingsFromProto(req.settings()));
  if (settings.threads == 0) settings.threads = options_.job_threads;
  DELTAVOL_ASSIGN_OR_RETURN(io::MeshFormat mesh_format, MeshFormatOf(req));
  DELTAVOL_ASSIGN_OR_RETURN(io::CloudFormat scan_format, ScanFormatOf(req));
  DELTAVOL_ASSIGN_OR_RETURN(auto initial, InitialTransformOf(req));

  // Everything of this job, BVH build included, runs in its own arena: no process-wide limits.
  tbb::task_arena arena(settings.threads > 0 ? settings.threads : tbb::task_arena::automatic);
  Status status;
  arena.execute([&] {
    status = Run(job, settings, mesh_format, scan_format, initial, cancel, progress, out);
  });
  return status;
}

}  // namespace deltavol::server
