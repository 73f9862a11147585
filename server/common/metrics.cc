#include "common/metrics.h"

#include <grpcpp/support/server_interceptor.h>
#include <prometheus/collectable.h>
#include <prometheus/counter.h>
#include <prometheus/exposer.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/metric_family.h>
#include <prometheus/registry.h>

#include <chrono>
#include <exception>
#include <mutex>

namespace deltavol::server {
namespace {

const prometheus::Histogram::BucketBoundaries& SecondsBuckets() {
  static const prometheus::Histogram::BucketBoundaries b = {0.001, 0.005, 0.02, 0.1, 0.5, 1,   2,
                                                            5,     10,    30,   60,  300, 1800};
  return b;
}

const char* CodeName(int code) {
  static constexpr const char* kNames[] = {"OK",
                                           "CANCELLED",
                                           "UNKNOWN",
                                           "INVALID_ARGUMENT",
                                           "DEADLINE_EXCEEDED",
                                           "NOT_FOUND",
                                           "ALREADY_EXISTS",
                                           "PERMISSION_DENIED",
                                           "RESOURCE_EXHAUSTED",
                                           "FAILED_PRECONDITION",
                                           "ABORTED",
                                           "OUT_OF_RANGE",
                                           "UNIMPLEMENTED",
                                           "INTERNAL",
                                           "UNAVAILABLE",
                                           "DATA_LOSS",
                                           "UNAUTHENTICATED"};
  return code >= 0 && code <= 16 ? kNames[code] : "UNKNOWN";
}

// deltavol_queue_jobs, read from the store at every scrape.
class QueueCollectable : public prometheus::Collectable {
 public:
  std::vector<prometheus::MetricFamily> Collect() const override {
    Metrics::QueueCounts counts;
    {
      std::lock_guard<std::mutex> lock(mu_);
      counts = counts_;
    }
    prometheus::MetricFamily f;
    f.name = "deltavol_queue_jobs";
    f.help = "Jobs in the store by state and priority";
    f.type = prometheus::MetricType::Gauge;
    if (counts) {
      for (const auto& [state, priority, n] : counts()) {
        prometheus::ClientMetric m;
        m.label = {{"state", state}, {"priority", std::to_string(priority)}};
        m.gauge.value = static_cast<double>(n);
        f.metric.push_back(std::move(m));
      }
    }
    return {f};
  }
  void Set(Metrics::QueueCounts c) {
    std::lock_guard<std::mutex> lock(mu_);
    counts_ = std::move(c);
  }

 private:
  mutable std::mutex mu_;
  Metrics::QueueCounts counts_;
};

}  // namespace

struct Metrics::Impl {
  std::shared_ptr<prometheus::Registry> registry = std::make_shared<prometheus::Registry>();
  std::shared_ptr<QueueCollectable> queue = std::make_shared<QueueCollectable>();
  prometheus::Family<prometheus::Counter>& rpcs = prometheus::BuildCounter()
                                                      .Name("deltavol_rpc_requests_total")
                                                      .Help("RPCs by final status")
                                                      .Register(*registry);
  prometheus::Family<prometheus::Histogram>& rpc_seconds =
      prometheus::BuildHistogram()
          .Name("deltavol_rpc_duration_seconds")
          .Help("RPC durations")
          .Register(*registry);
  prometheus::Family<prometheus::Counter>& jobs = prometheus::BuildCounter()
                                                      .Name("deltavol_jobs_finished_total")
                                                      .Help("Jobs finished, by final state")
                                                      .Register(*registry);
  prometheus::Family<prometheus::Histogram>& job_seconds =
      prometheus::BuildHistogram()
          .Name("deltavol_job_duration_seconds")
          .Help("Duration of a job's finishing attempt")
          .Register(*registry);
  prometheus::Family<prometheus::Histogram>& stage_seconds =
      prometheus::BuildHistogram()
          .Name("deltavol_stage_duration_seconds")
          .Help("Pipeline stage durations (report.json timings_s)")
          .Register(*registry);
  prometheus::Counter& upload_bytes = prometheus::BuildCounter()
                                          .Name("deltavol_upload_bytes_total")
                                          .Help("Bytes accepted by ContentStore.Write")
                                          .Register(*registry)
                                          .Add({});
  prometheus::Family<prometheus::Counter>& bvh = prometheus::BuildCounter()
                                                     .Name("deltavol_bvh_cache_requests_total")
                                                     .Help("Reference-mesh (BVH) cache lookups")
                                                     .Register(*registry);
  prometheus::Gauge& bvh_bytes = prometheus::BuildGauge()
                                     .Name("deltavol_bvh_cache_bytes")
                                     .Help("Bytes held by the BVH cache")
                                     .Register(*registry)
                                     .Add({});
  prometheus::Family<prometheus::Gauge>& workers = prometheus::BuildGauge()
                                                       .Name("deltavol_workers")
                                                       .Help("Workers, busy and total")
                                                       .Register(*registry);
  prometheus::Counter& busy_seconds = prometheus::BuildCounter()
                                          .Name("deltavol_worker_busy_seconds_total")
                                          .Help("Seconds workers spent running jobs")
                                          .Register(*registry)
                                          .Add({});
  std::mutex mu;
  std::unique_ptr<prometheus::Exposer> exposer;
  int port = 0;
};

Metrics::Metrics() : impl_(std::make_unique<Impl>()) {}

Metrics& Metrics::Get() {
  static Metrics* m = new Metrics();  // never destroyed: used until the process exits
  return *m;
}

void Metrics::RpcDone(const std::string& method, int code, double seconds) {
  impl_->rpcs.Add({{"method", method}, {"code", CodeName(code)}}).Increment();
  impl_->rpc_seconds.Add({{"method", method}}, SecondsBuckets()).Observe(seconds);
}

void Metrics::JobFinished(const std::string& state, double seconds) {
  impl_->jobs.Add({{"state", state}}).Increment();
  impl_->job_seconds.Add({{"state", state}}, SecondsBuckets()).Observe(seconds);
}

void Metrics::StageSeconds(const std::string& stage, double seconds) {
  impl_->stage_seconds.Add({{"stage", stage}}, SecondsBuckets()).Observe(seconds);
}

void Metrics::UploadBytes(uint64_t bytes) {
  impl_->upload_bytes.Increment(static_cast<double>(bytes));
}

void Metrics::BvhCache(bool hit, uint64_t bytes_now) {
  impl_->bvh.Add({{"result", hit ? "hit" : "miss"}}).Increment();
  impl_->bvh_bytes.Set(static_cast<double>(bytes_now));
}

void Metrics::Workers(int busy, int total) {
  impl_->workers.Add({{"state", "busy"}}).Set(busy);
  impl_->workers.Add({{"state", "total"}}).Set(total);
}

void Metrics::WorkerBusySeconds(double seconds) { impl_->busy_seconds.Increment(seconds); }

void Metrics::SetQueueCounts(QueueCounts counts) { impl_->queue->Set(std::move(counts)); }

Status Metrics::Expose(const std::string& listen) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  if (listen.empty() || listen.find(':') == std::string::npos) {
    return InvalidArgumentError("--metrics-listen must be host:port, not '" + listen + "'");
  }
  try {
    auto exposer = std::make_unique<prometheus::Exposer>(listen);
    exposer->RegisterCollectable(impl_->registry);
    exposer->RegisterCollectable(impl_->queue);
    const auto ports = exposer->GetListeningPorts();
    impl_->port = ports.empty() ? 0 : ports[0];
    impl_->exposer = std::move(exposer);
  } catch (const std::exception& e) {
    return Status(StatusCode::kUnavailable, "cannot serve metrics on " + listen + ": " + e.what());
  }
  return OkStatus();
}

int Metrics::port() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->port;
}

void Metrics::StopExposing() {
  std::lock_guard<std::mutex> lock(impl_->mu);
  impl_->exposer.reset();
  impl_->port = 0;
}

namespace {

class RpcInterceptor : public grpc::experimental::Interceptor {
 public:
  explicit RpcInterceptor(grpc::experimental::ServerRpcInfo* info)
      : method_(info->method()), start_(std::chrono::steady_clock::now()) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(
            grpc::experimental::InterceptionHookPoints::PRE_SEND_STATUS)) {
      const double s =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
      Metrics::Get().RpcDone(method_, methods->GetSendStatus().error_code(), s);
    }
    methods->Proceed();
  }

 private:
  std::string method_;
  std::chrono::steady_clock::time_point start_;
};

class RpcInterceptorFactory : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    return new RpcInterceptor(info);
  }
};

}  // namespace

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> Metrics::Interceptor() {
  return std::make_unique<RpcInterceptorFactory>();
}

}  // namespace deltavol::server
