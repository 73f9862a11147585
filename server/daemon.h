// deltavold assembled: blob store + job store under --data-dir, scheduler and workers, the gRPC
// server (ContentStore, Jobs, grpc.health.v1, reflection). Used by main.cc and by in-process
// tests (listen on port 0).
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "common/cancel.h"
#include "common/status.h"
#include "io/read_settings.h"

namespace deltavol::server {

// grpc.health.v1 service names: "" is readiness (NOT_SERVING from the start of a drain);
// this one is liveness (SERVING until the process stops).
inline constexpr const char* kLivenessService = "deltavol.liveness";

inline io::ReadSettings DaemonReadLimits() {
  io::ReadSettings r;
  r.max_triangles = 10'000'000;
  r.max_points = 30'000'000;
  return r;
}

struct DaemonOptions {
  std::string listen = "127.0.0.1:50051";  // host:port; port 0 picks a free one
  // TLS on --listen (security/tls.h): PEM chain and key; with client_ca, client certificates
  // signed by it are required (mTLS). Reloaded on SIGHUP (Reload()).
  std::string tls_cert, tls_key, tls_client_ca;
  // Bearer tokens with roles (security/auth.h); "" = no check, every caller is an admin.
  std::string token_file;
  // Off loopback, --listen needs TLS and a token file, and --http-listen is refused (it has no
  // login), unless this is set: then both are served as asked, with a warning.
  bool allow_insecure = false;
  // grpc.health.v1 only, in plaintext, on host:port (Kubernetes' gRPC probes cannot do TLS);
  // "" = not served (health is always on --listen too).
  std::string health_listen;
  std::string data_dir = "./deltavol-data";
  // The job store (storage/open_job_store.h): "" = SQLite in data_dir (one daemon per data dir);
  // postgres://... = shared by replicas, whose data_dir (the blobs) is then one shared directory.
  std::string store;
  int64_t lease_s = 30;  // shared stores: a running job's lease
  // Prometheus /metrics on host:port (common/metrics.h); "" = not served (still recorded).
  std::string metrics_listen;
  // The read-only queue web page on host:port (web/queue_page.h); "" = not served.
  std::string http_listen;
  int workers = 1;      // jobs running at once
  int job_threads = 0;  // TBB threads per job; 0 = all cores
  int64_t max_queued = 1000;
  int64_t max_blob_bytes = 4LL << 30;
  int max_uploads = 64;            // Write streams open at once, in all
  int max_uploads_per_client = 8;  // ... and per client address
  // Partial uploads not written for this long are removed, at start and then every quarter of
  // it (at most hourly); 0 keeps them forever.
  int64_t upload_expiry_s = 86400;
  int64_t max_message_bytes = 4 << 20;  // gRPC receive limit
  // Disk budget of the blob store (blobs + partial uploads), 0 = none: least recently used
  // blobs no queued or running job needs, and not used for store_keep_recent_s, are removed to
  // make room; beyond, uploads and job outputs fail RESOURCE_EXHAUSTED (storage/disk_blob_store.h).
  int64_t max_store_bytes = 0;
  int64_t store_keep_recent_s = 600;
  int max_attempts = 3;
  int64_t job_timeout_s = 3600;
  int64_t drain_timeout_s = 30;            // SIGTERM: wait this long for running jobs
  uint64_t mesh_cache_bytes = 2ULL << 30;  // BVH cache budget; 0 disables it
  // Parser limits for job inputs, lower than the CLI's: a job holds its mesh's index (~350 B a
  // triangle) and its scan's neighbourhoods (~200 B a point) at once (docs/benchmarks.md), so
  // these defaults keep one job within a few GiB (a 255-index PLY polygon soup stops at 10 M
  // triangles).
  io::ReadSettings read = DaemonReadLimits();
  // Test instrumentation only (no flag sets it): called on the worker before each attempt's
  // real work, e.g. to hold a job RUNNING until the test releases or cancels it; a non-OK status
  // fails that attempt as if the work had (fault injection for the retry path).
  std::function<Status(const std::string& job_id, int attempt, const CancelToken& cancel)>
      before_attempt;
};

// glibc malloc settings for a process that streams blobs in 16 KiB - 1 MiB messages: keep
// buffers up to 4 MiB on the heap instead of fresh mmap()s (each would be paged in again, at a
// few hundred MB/s on VMs), return memory to the OS above 64 MiB of free heap top, and use at
// most one malloc arena per core (glibc's default is 8 per core: gRPC's network threads
// allocate the buffers other threads free, and with an arena each that memory went back to the
// OS and was paged in again: docs/benchmarks.md).
// Called by deltavold's main (and by benchmarks embedding the daemon) before any thread starts.
void TuneAllocator();

class Daemon {
 public:
  // INVALID_ARGUMENT for bad options or an unusable data dir; UNAVAILABLE if it cannot listen.
  static StatusOr<std::unique_ptr<Daemon>> Start(const DaemonOptions& options);
  ~Daemon();

  int port() const;
  int health_port() const;   // 0 when --health-listen is not served
  int metrics_port() const;  // 0 when metrics are not served
  int http_port() const;     // 0 when the queue page is not served
  // Upload streams open now (for tests and metrics).
  int open_uploads() const;
  // SIGHUP: reads the token file and the TLS files again. A bad file is refused with the
  // reason and the served tokens or certificates stay (the status says which failed).
  Status Reload();
  // Graceful stop: health NOT_SERVING, Submit UNAVAILABLE, no new claims; running jobs get
  // drain_timeout_s to finish, then are cancelled and queued again; watchers are closed; the
  // gRPC server shuts down. Idempotent.
  void Shutdown();

  struct Impl;

 private:
  explicit Daemon(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::server
