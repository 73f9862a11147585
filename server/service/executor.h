// Runs one attempt of a job for the scheduler: reads the input blobs, prepares the reference
// mesh (through the MeshCache), runs pipeline::RunRepair inside the job's own tbb::task_arena and
// stores the outputs as blobs. Exactly what `deltavol run` does with local files.
#pragma once

#include "common/cancel.h"
#include "deltavol/v1/jobs.pb.h"
#include "io/read_settings.h"
#include "service/mesh_cache.h"
#include "storage/blob_store.h"

namespace deltavol::server {

struct ExecutorOptions {
  int job_threads = 0;    // threads per job when the request sets none; 0 = all cores
  io::ReadSettings read;  // parser limits (points, triangles, bytes)
};

class JobExecutor {
 public:
  JobExecutor(BlobStore* blobs, MeshCache* meshes, ExecutorOptions options)
      : blobs_(blobs), meshes_(meshes), options_(options) {}
  // Fills out->result and out->mesh_cache_hit. Errors as pipeline::RunRepair, plus NOT_FOUND /
  // INVALID_ARGUMENT for missing or unparsable inputs.
  Status Execute(const v1::Job& job, const CancelToken& cancel, const ProgressFn& progress,
                 v1::Job* out);

 private:
  Status Run(const v1::Job& job, const pipeline::PipelineSettings& settings,
             io::MeshFormat mesh_format, io::CloudFormat scan_format,
             const std::optional<registration::Transform>& initial, const CancelToken& cancel,
             const ProgressFn& progress, v1::Job* out);

  BlobStore* blobs_;
  MeshCache* meshes_;
  ExecutorOptions options_;
};

}  // namespace deltavol::server
