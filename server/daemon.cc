#include "daemon.h"

#include <fcntl.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <malloc.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <set>
#include <thread>

#include "common/log.h"
#include "common/metrics.h"
#include "digest/digest.h"
#include "pipeline/pipeline.h"
#include "queue/job_events.h"
#include "queue/scheduler.h"
#include "security/auth.h"
#include "security/tls.h"
#include "service/cas_service.h"
#include "service/executor.h"
#include "service/jobs_service.h"
#include "service/mesh_cache.h"
#include "storage/disk_blob_store.h"
#include "storage/open_job_store.h"
#include "web/queue_page.h"

namespace deltavol::server {

struct Daemon::Impl {
  DaemonOptions options;
  std::unique_ptr<DiskBlobStore> blobs;
  std::unique_ptr<JobStore> jobs;
  std::unique_ptr<MeshCache> meshes;
  std::unique_ptr<JobExecutor> executor;
  JobEvents events;
  std::unique_ptr<Scheduler> scheduler;
  std::unique_ptr<CasService> cas_service;
  std::unique_ptr<JobsService> jobs_service;
  std::shared_ptr<Authenticator> auth;
  std::unique_ptr<ServerTls> tls;  // declared before the server: outlives it
  std::unique_ptr<grpc::Server> server;
  std::unique_ptr<grpc::Server> health_server;  // --health-listen
  int health_port = 0;
  std::unique_ptr<QueuePage> page;  // before the scheduler and the stores go
  int port = 0;
  // flock on <data-dir>/LOCK: exclusive with the SQLite store (one daemon per data dir), shared
  // with a shared store (replicas share the blobs; an SQLite daemon cannot join them).
  int lock_fd = -1;
  std::once_flag shutdown_once;
  // Expires abandoned partial uploads (upload_expiry_s) until stopped.
  std::mutex sweep_mu;
  std::condition_variable sweep_cv;
  bool sweep_stop = false;
  std::thread sweeper;
  void StopSweeper() {
    {
      std::lock_guard<std::mutex> lock(sweep_mu);
      sweep_stop = true;
    }
    sweep_cv.notify_all();
    if (sweeper.joinable()) sweeper.join();
  }
  ~Impl() {
    StopSweeper();
    if (lock_fd >= 0) ::close(lock_fd);
  }
};

namespace {

void ExpireUploads(DiskBlobStore* blobs, int64_t expiry_s) {
  const auto [count, bytes] = blobs->ExpireUploads(std::chrono::seconds(expiry_s));
  if (count > 0) {
    Logger("cas")->info("removed {} partial upload(s) of {} bytes not written for {} s", count,
                        bytes, expiry_s);
  }
}

// This process in lease records: host, pid and start time (a restarted pid is another owner).
std::string ProcessName() {
  char host[256] = {};
  ::gethostname(host, sizeof host - 1);
  return std::string(host) + ":" + std::to_string(::getpid()) + ":" +
         std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(
                            std::chrono::system_clock::now().time_since_epoch())
                            .count());
}

Status CheckOptions(const DaemonOptions& o) {
  if (o.workers < 1 || o.workers > 256)
    return InvalidArgumentError("--workers must be in [1, 256]");
  if (o.job_threads < 0 || o.job_threads > 1024) {
    return InvalidArgumentError("--job-threads must be in [0, 1024]");
  }
  if (o.max_queued < 1) return InvalidArgumentError("--max-queued must be >= 1");
  if (o.max_blob_bytes < 1) return InvalidArgumentError("--max-blob-bytes must be >= 1");
  if (o.max_store_bytes < 0) return InvalidArgumentError("--max-store-bytes must be >= 0");
  if (o.max_store_bytes > 0 && o.max_store_bytes < o.max_blob_bytes) {
    return InvalidArgumentError(
        "--max-store-bytes must be 0 (no budget) or at least --max-blob-bytes (" +
        std::to_string(o.max_blob_bytes) + "): the largest accepted blob must fit");
  }
  if (o.store_keep_recent_s < 0) {
    return InvalidArgumentError("--store-keep-recent must be >= 0 s");
  }
  if (o.upload_expiry_s < 0) return InvalidArgumentError("--upload-expiry must be >= 0 s");
  if (o.max_uploads < 1 || o.max_uploads_per_client < 1) {
    return InvalidArgumentError("--max-uploads and --max-uploads-per-client must be >= 1");
  }
  if (o.max_message_bytes < (64 << 10)) {
    return InvalidArgumentError("--max-message-bytes must be >= 65536");
  }
  if (o.max_attempts < 1 || o.max_attempts > 100) {
    return InvalidArgumentError("--max-attempts must be in [1, 100]");
  }
  if (o.job_timeout_s < 1) return InvalidArgumentError("--job-timeout must be >= 1 s");
  if (o.drain_timeout_s < 0) return InvalidArgumentError("--drain-timeout must be >= 0 s");
  if (o.data_dir.empty()) return InvalidArgumentError("--data-dir must not be empty");
  if (o.lease_s < 2 || o.lease_s > 3600) {
    return InvalidArgumentError("--lease must be in [2, 3600] s");
  }
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    return InvalidArgumentError("TLS needs both --tls-cert and --tls-key");
  }
  if (!o.tls_client_ca.empty() && o.tls_cert.empty()) {
    return InvalidArgumentError("--tls-client-ca needs --tls-cert and --tls-key");
  }
  if (!o.allow_insecure) {
    if (!IsLoopbackAddress(o.listen) && (o.tls_cert.empty() || o.token_file.empty())) {
      return InvalidArgumentError(
          "--listen " + o.listen +
          " is not a loopback address: serving it needs --tls-cert, --tls-key and --token-file "
          "(docs/security.md), or --allow-insecure to serve it " +
          (o.tls_cert.empty() ? "in plaintext" : "") +
          (o.tls_cert.empty() && o.token_file.empty() ? " and " : "") +
          (o.token_file.empty() ? "without authentication" : ""));
    }
    if (!o.http_listen.empty() && !IsLoopbackAddress(o.http_listen)) {
      return InvalidArgumentError("--http-listen " + o.http_listen +
                                  " is not a loopback address: the queue page has no login; "
                                  "serve it on 127.0.0.1, or give --allow-insecure");
    }
  }
  return OkStatus();
}

// A plaintext server with grpc.health.v1 only (the default health service).
StatusOr<std::unique_ptr<grpc::Server>> StartHealthServer(const std::string& listen, int* port) {
  grpc::ServerBuilder builder;
  builder.AddListeningPort(listen, grpc::InsecureServerCredentials(), port);
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.SetMaxReceiveMessageSize(64 << 10);
  auto server = builder.BuildAndStart();
  if (!server || *port == 0) {
    return Status(StatusCode::kUnavailable, "cannot listen on --health-listen " + listen +
                                                ": the port is taken or the address is not "
                                                "this host's");
  }
  return server;
}

// Health of the main server and of the health-only one.
void SetServing(Daemon::Impl* impl, const std::string& service, bool serving) {
  for (grpc::Server* s : {impl->server.get(), impl->health_server.get()}) {
    if (s) s->GetHealthCheckService()->SetServingStatus(service, serving);
  }
}

}  // namespace

void TuneAllocator() {
  mallopt(M_MMAP_THRESHOLD, 4 << 20);
  mallopt(M_TRIM_THRESHOLD, 64 << 20);
  mallopt(M_ARENA_MAX, static_cast<int>(std::max(2u, std::thread::hardware_concurrency())));
}

Daemon::Daemon(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

Daemon::~Daemon() { Shutdown(); }

int Daemon::open_uploads() const { return impl_->cas_service->open_uploads(); }

int Daemon::port() const { return impl_->port; }

int Daemon::health_port() const { return impl_->health_port; }

Status Daemon::Reload() {
  auto log = Logger("deltavold");
  Status result = OkStatus();
  if (impl_->auth->enabled()) {
    if (Status st = impl_->auth->Reload(); st.ok()) {
      log->info("reloaded {}: {} token(s)", impl_->auth->path(), impl_->auth->tokens());
    } else {
      log->error("kept the served tokens: {}", st.ToString());
      result = st;
    }
  }
  if (impl_->tls) {
    if (Status st = impl_->tls->Reload(); st.ok()) {
      log->info("reloaded TLS: {} (new connections, within a second)", impl_->tls->Describe());
    } else {
      log->error("kept the served certificate: {}", st.ToString());
      if (result.ok()) result = st;
    }
  }
  return result;
}

int Daemon::metrics_port() const { return Metrics::Get().port(); }

int Daemon::http_port() const { return impl_->page ? impl_->page->port() : 0; }

namespace {

// The data dir, the job store (first: its errors say more than a lock conflict would), the
// data dir's lock, the blob store with its upload sweeper and disk budget.
Status OpenStorage(const DaemonOptions& options, Daemon::Impl* impl) {
  std::error_code ec;
  std::filesystem::create_directories(options.data_dir, ec);
  if (ec)
    return InvalidArgumentError(options.data_dir + ": cannot create --data-dir: " + ec.message());
  // The store first: its errors (a wrong URL, PostgreSQL down, a newer schema) say more than a
  // lock conflict would.
  DELTAVOL_ASSIGN_OR_RETURN(impl->jobs, OpenJobStore(options.store, options.data_dir));
  const bool shared = impl->jobs->shared();
  const std::string lock_path = options.data_dir + "/LOCK";
  impl->lock_fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (impl->lock_fd < 0) return InvalidArgumentError(lock_path + ": cannot open");
  if (::flock(impl->lock_fd, (shared ? LOCK_SH : LOCK_EX) | LOCK_NB) != 0) {
    return FailedPreconditionError(
        options.data_dir + (shared ? " is in use by a deltavold with its own SQLite store"
                                   : " is in use by another deltavold (one daemon per --data-dir "
                                     "with the SQLite store)"));
  }
  DELTAVOL_ASSIGN_OR_RETURN(impl->blobs, DiskBlobStore::Open(options.data_dir + "/cas"));
  if (options.upload_expiry_s > 0) {
    ExpireUploads(impl->blobs.get(), options.upload_expiry_s);
    const auto period =
        std::chrono::seconds(std::clamp<int64_t>(options.upload_expiry_s / 4, 1, 3600));
    Daemon::Impl* self = impl;
    impl->sweeper = std::thread([self, period] {
      std::unique_lock<std::mutex> lock(self->sweep_mu);
      while (!self->sweep_cv.wait_for(lock, period, [self] { return self->sweep_stop; })) {
        lock.unlock();
        ExpireUploads(self->blobs.get(), self->options.upload_expiry_s);
        lock.lock();
      }
    });
  }
  if (options.max_store_bytes > 0) {
    JobStore* store = impl->jobs.get();
    impl->blobs->SetBudget({options.max_store_bytes,
                            std::chrono::seconds(options.store_keep_recent_s),
                            [store]() -> StatusOr<std::set<std::string>> {
                              std::set<std::string> pinned;
                              ListQuery q;
                              q.states = {v1::QUEUED, v1::RUNNING};
                              q.limit = 1000;
                              while (true) {
                                DELTAVOL_ASSIGN_OR_RETURN(auto page, store->List(q));
                                for (const v1::Job& j : page.jobs) {
                                  pinned.insert(digest::ToString(j.request().mesh()));
                                  pinned.insert(digest::ToString(j.request().scan()));
                                }
                                if (page.next_before_seq <= 0) return pinned;
                                q.before_seq = page.next_before_seq;
                              }
                            }});
  }
  return OkStatus();
}

// The mesh cache, the executor, the scheduler, the credentials and the two gRPC services.
Status MakeServices(const DaemonOptions& options, Daemon::Impl* impl) {
  impl->meshes = std::make_unique<MeshCache>(options.mesh_cache_bytes);
  impl->executor = std::make_unique<JobExecutor>(
      impl->blobs.get(), impl->meshes.get(), ExecutorOptions{options.job_threads, options.read});

  SchedulerOptions so;
  so.workers = options.workers;
  so.max_queued = options.max_queued;
  so.max_attempts = options.max_attempts;
  so.default_timeout_s = options.job_timeout_s;
  so.lease = std::chrono::seconds(options.lease_s);
  so.heartbeat = std::min<std::chrono::milliseconds>(std::chrono::milliseconds(500), so.lease / 4);
  so.owner = ProcessName();
  if (impl->jobs->shared()) so.poll = std::chrono::seconds(5);  // LISTEN/NOTIFY wakes them first
  JobExecutor* executor = impl->executor.get();
  auto hook = options.before_attempt;
  impl->scheduler = std::make_unique<Scheduler>(
      impl->jobs.get(), &impl->events,
      [executor, hook](const v1::Job& job, const CancelToken& cancel, const ProgressFn& progress,
                       v1::Job* out) {
        if (hook) DELTAVOL_RETURN_IF_ERROR(hook(job.id(), job.attempt(), cancel));
        return executor->Execute(job, cancel, progress, out);
      },
      so);

  DELTAVOL_ASSIGN_OR_RETURN(impl->auth, Authenticator::Open(options.token_file));
  if (!options.tls_cert.empty()) {
    DELTAVOL_ASSIGN_OR_RETURN(
        impl->tls, ServerTls::Open({options.tls_cert, options.tls_key, options.tls_client_ca}));
  }
  impl->cas_service =
      std::make_unique<CasService>(impl->blobs.get(), impl->auth.get(),
                                   CasOptions{options.max_blob_bytes, 1 << 20, options.max_uploads,
                                              options.max_uploads_per_client});
  JobsOptions jo;
  jo.max_blob_bytes = options.max_blob_bytes;
  jo.max_message_bytes = options.max_message_bytes;
  jo.max_queued = options.max_queued;
  jo.workers = options.workers;
  jo.default_timeout_s = options.job_timeout_s;
  jo.max_attempts = options.max_attempts;
  impl->jobs_service = std::make_unique<JobsService>(impl->scheduler.get(), &impl->events,
                                                     impl->blobs.get(), impl->auth.get(), jo);

  return OkStatus();
}

// Metrics, the gRPC server on --listen, the health server and the queue page.
Status StartServers(const DaemonOptions& options, Daemon::Impl* impl) {
  auto log = Logger("deltavold");
  Metrics::Get().Workers(0, options.workers);
  if (!options.metrics_listen.empty()) {
    DELTAVOL_RETURN_IF_ERROR(Metrics::Get().Expose(options.metrics_listen));
    log->info("metrics on {} (metrics port {})", options.metrics_listen, Metrics::Get().port());
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen,
                           impl->tls ? impl->tls->Credentials() : grpc::InsecureServerCredentials(),
                           &impl->port);
  // gRPC sets SO_REUSEPORT by default: a second daemon on the same port would listen too, and
  // the kernel would share the connections between the two (each with its own queue).
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.SetMaxReceiveMessageSize(static_cast<int>(options.max_message_bytes));
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> interceptors;
  interceptors.push_back(Metrics::Interceptor());  // RED per RPC
  builder.experimental().SetInterceptorCreators(std::move(interceptors));
  builder.RegisterService(impl->cas_service.get());
  builder.RegisterService(impl->jobs_service.get());
  impl->server = builder.BuildAndStart();
  if (!impl->server || impl->port == 0) {
    return Status(StatusCode::kUnavailable,
                  "cannot listen on " + options.listen +
                      ": the port is taken (another daemon?) or the address is not this host's");
  }
  if (!options.health_listen.empty()) {
    DELTAVOL_ASSIGN_OR_RETURN(impl->health_server,
                              StartHealthServer(options.health_listen, &impl->health_port));
  }
  // The queue page before any worker starts (a taken port fails the start with nothing run).
  if (!options.http_listen.empty()) {
    DELTAVOL_ASSIGN_OR_RETURN(
        impl->page, QueuePage::Start(options.http_listen, impl->scheduler.get(), impl->blobs.get(),
                                     std::string("deltavold ") + DELTAVOL_VERSION + ", pipeline " +
                                         pipeline::kPipelineVersion));
    log->info("queue page on {} (http port {})", options.http_listen, impl->page->port());
  }
  return OkStatus();
}

// What is served where, and the warnings for what --allow-insecure let through.
void LogStart(const Daemon::Impl& i, const DaemonOptions& options) {
  const Daemon::Impl* impl = &i;
  auto log = Logger("deltavold");
  if (!IsLoopbackAddress(options.listen) && (!impl->tls || !impl->auth->enabled())) {
    log->warn("--allow-insecure: {} is served {}{}{} to anyone who reaches it", options.listen,
              impl->tls ? "" : "in plaintext", !impl->tls && !impl->auth->enabled() ? " and " : "",
              impl->auth->enabled() ? "" : "without authentication");
  }
  if (!options.http_listen.empty() && !IsLoopbackAddress(options.http_listen)) {
    log->warn("--allow-insecure: the queue page on {} has no login", options.http_listen);
  }
  if (impl->tls) log->info("TLS: {}", impl->tls->Describe());
  if (impl->auth->enabled()) {
    log->info("tokens: {} from {}", impl->auth->tokens(), impl->auth->path());
  }
  log->info("listening on {} (port {}), data dir {}, store {}, {} worker(s), {} thread(s) per job",
            options.listen, impl->port, options.data_dir,
            DescribeStore(options.store, options.data_dir), options.workers,
            options.job_threads > 0 ? std::to_string(options.job_threads) : "all");
}

}  // namespace

StatusOr<std::unique_ptr<Daemon>> Daemon::Start(const DaemonOptions& options) {
  DELTAVOL_RETURN_IF_ERROR(CheckOptions(options));
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  DELTAVOL_RETURN_IF_ERROR(OpenStorage(options, impl.get()));
  DELTAVOL_RETURN_IF_ERROR(MakeServices(options, impl.get()));
  DELTAVOL_RETURN_IF_ERROR(StartServers(options, impl.get()));
  // Recovery and workers only once the port is ours (a second daemon on the same data dir
  // would fail above if it used the same port; the data dir is one daemon's).
  DELTAVOL_RETURN_IF_ERROR(impl->scheduler->Start());
  // Queue depth for the metrics, read from the store at every scrape (set once the daemon is
  // up: Shutdown clears it before the store goes).
  JobStore* store = impl->jobs.get();
  Metrics::Get().SetQueueCounts([store] {
    std::vector<std::tuple<std::string, int, int64_t>> out;
    auto counts = store->CountByStateAndPriority();
    if (counts.ok()) {
      for (const auto& c : *counts) {
        out.emplace_back(v1::JobState_Name(c.state), c.priority, c.jobs);
      }
    }
    return out;
  });
  SetServing(impl.get(), "", true);
  // Liveness (Kubernetes' gRPC liveness probe asks for this service): serving as long as the
  // process works, also while it drains, when the overall status ("", readiness) is NOT_SERVING.
  SetServing(impl.get(), kLivenessService, true);
  LogStart(*impl, options);
  return std::unique_ptr<Daemon>(new Daemon(std::move(impl)));
}

void Daemon::Shutdown() {
  std::call_once(impl_->shutdown_once, [this] {
    auto log = Logger("deltavold");
    log->info("shutting down: not serving, draining for up to {} s",
              impl_->options.drain_timeout_s);
    SetServing(impl_.get(), "", false);
    impl_->StopSweeper();
    impl_->scheduler->Drain(std::chrono::steady_clock::now() +
                            std::chrono::seconds(impl_->options.drain_timeout_s));
    impl_->events.CloseAll();
    // gRPC waits for idle client connections until the deadline; calls still in flight get a
    // second (uploads are resumable, watchers were closed above).
    impl_->server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
    impl_->server->Wait();
    if (impl_->health_server) {
      impl_->health_server->Shutdown(std::chrono::system_clock::now());
      impl_->health_server->Wait();
    }
    impl_->page.reset();
    Metrics::Get().SetQueueCounts(nullptr);  // the store goes with this daemon
    if (!impl_->options.metrics_listen.empty()) Metrics::Get().StopExposing();
    log->info("stopped");
  });
}

}  // namespace deltavol::server
