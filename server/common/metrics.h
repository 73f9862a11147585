// Prometheus metrics of deltavold (prometheus-cpp, docs/observability.md). One registry
// per process: the components record into it whether or not it is exposed; --metrics-listen
// serves it over HTTP at /metrics. Names:
//   deltavol_rpc_requests_total{method, code}      counter  every RPC by final status
//   deltavol_rpc_duration_seconds{method}          histogram
//   deltavol_jobs_finished_total{state}            counter  SUCCEEDED, FAILED, CANCELLED
//   deltavol_job_duration_seconds{state}           histogram  one attempt, claim to commit
//   deltavol_stage_duration_seconds{stage}         histogram  report.json's stage timings
//   deltavol_queue_jobs{state, priority}           gauge    read from the store at scrape time
//   deltavol_upload_bytes_total                    counter  bytes accepted by ContentStore.Write
//   deltavol_bvh_cache_requests_total{result}      counter  hit, miss
//   deltavol_bvh_cache_bytes                       gauge
//   deltavol_workers{state}                        gauge    busy, total
//   deltavol_worker_busy_seconds_total             counter  summed over workers
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "common/status.h"

namespace grpc::experimental {
class ServerInterceptorFactoryInterface;
}

namespace deltavol::server {

class Metrics {
 public:
  static Metrics& Get();  // the process's registry

  void RpcDone(const std::string& method, int code, double seconds);
  void JobFinished(const std::string& state, double seconds);
  void StageSeconds(const std::string& stage, double seconds);
  void UploadBytes(uint64_t bytes);
  void BvhCache(bool hit, uint64_t bytes_now);
  void Workers(int busy, int total);
  void WorkerBusySeconds(double seconds);
  // Called at every scrape: (state name, priority, count) of the store's jobs.
  using QueueCounts = std::function<std::vector<std::tuple<std::string, int, int64_t>>()>;
  void SetQueueCounts(QueueCounts counts);

  // Serves /metrics on host:port (port 0: any free one). INVALID_ARGUMENT for a bad address,
  // UNAVAILABLE when it cannot listen.
  Status Expose(const std::string& listen);
  int port() const;  // 0 when not exposed
  void StopExposing();

  // A gRPC server interceptor that records every RPC (RED).
  static std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> Interceptor();

  struct Impl;

 private:
  Metrics();
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::server
