// deltavold: the delta-volume daemon. See --help.
#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "common/log.h"
#include "daemon.h"
#include "pipeline/pipeline.h"
#include "queue/scheduler.h"

namespace {

using deltavol::server::DaemonOptions;

constexpr const char* kHelp = R"(Usage: deltavold [options]

The deltavol daemon: scanning stations and MES systems upload reference meshes and scans
(content-addressed, resumable), submit repair jobs, watch them and fetch the delta-volume STLs
and reports over gRPC (proto/deltavol/v1). Jobs are stored durably under --data-dir (SQLite +
on-disk blob store), or in PostgreSQL for several replicas (--store): a job accepted by Submit
survives a crash or a kill and is completed after the restart (or by another replica).

Every option can also be set by an environment variable: DELTAVOL_ + the option's name in upper
case with '-' as '_' (e.g. DELTAVOL_DATA_DIR). Flags override the environment.

Options:
  --listen HOST:PORT       address to serve on (default 127.0.0.1:50051; port 0 = any free)
  --tls-cert PEM           serve --listen with TLS: the certificate chain (server first)
  --tls-key PEM            ... and its private key (unencrypted; chmod 600)
  --tls-client-ca PEM      require client certificates signed by this CA (mTLS)
  --token-file PATH        bearer tokens with roles submit, read, admin (hashes only:
                           '<name> <role> sha256:<hex>' a line; scripts/new-token.sh);
                           without it every caller is an admin (docs/security.md)
  --allow-insecure         serve a non-loopback --listen without TLS or without tokens, and a
                           non-loopback --http-listen (no login); refused otherwise
  --health-listen HOST:PORT
                           grpc.health.v1 only, in plaintext (Kubernetes gRPC probes, which
                           cannot do TLS); default: not served (health is on --listen too)
  --data-dir DIR           jobs database and blob store (default ./deltavol-data); one daemon
                           per directory, on a local disk (with --store postgres://...: the
                           blobs only, one directory that every replica mounts)
  --store S                job store: sqlite (default, in --data-dir), sqlite:PATH, or
                           postgres://user@host:port/db (libpq URI) shared by several
                           daemons (docs/scale-out.md)
  --metrics-listen HOST:PORT
                           serve Prometheus metrics at http://HOST:PORT/metrics
                           (docs/observability.md; default: not served)
  --http-listen HOST:PORT  serve the read-only queue page at http://HOST:PORT/ (jobs, states,
                           progress, links to outputs; no authentication: a trusted address;
                           docs/observability.md; default: not served)
  --lease S                with a shared store: seconds a running job stays claimed without a
                           renewal (every 0.5 s) before another replica takes it (default 30)
  --workers N              jobs running at once (default 1)
  --job-threads N          threads per job (default 0 = all cores; each job runs in its own
                           TBB arena)
  --max-queued N           queued jobs beyond which Submit fails RESOURCE_EXHAUSTED with
                           RetryInfo (default 1000)
  --max-blob-bytes N       largest accepted blob (default 4294967296)
  --max-store-bytes N      disk budget of the blob store, blobs and partial uploads (default 0
                           = none): the least recently used blobs that no queued or running job
                           needs are removed to make room; beyond, RESOURCE_EXHAUSTED
  --store-keep-recent S    never remove a blob used (uploaded, looked up, read) in the last S
                           seconds (default 600)
  --max-uploads N          upload streams open at once; beyond, RESOURCE_EXHAUSTED with
                           RetryInfo (default 64)
  --max-uploads-per-client N
                           the same per client address (default 8)
  --upload-expiry S        remove partial uploads not written for S seconds, at start and
                           then every S/4 (at most hourly); 0 keeps them (default 86400)
  --max-message-bytes N    gRPC receive limit (default 4194304; uploads use 1 MiB chunks)
  --max-attempts N         attempts per job: daemon crashes mid-job and transient errors
                           count; then the job fails with the last error (default 3)
  --job-timeout S          default per-job time limit in seconds (default 3600)
  --drain-timeout S        on SIGTERM/SIGINT, seconds to let running jobs finish before they
                           are cancelled and queued again (default 30)
  --mesh-cache-mb N        memory for cached reference-mesh BVHs (default 2048; 0 = off)
  --max-points N           largest scan accepted by the parsers (default 30000000)
  --max-triangles N        largest mesh accepted by the parsers, counted after polygons are
                           split into triangles (default 10000000)
  --log-level L            trace, debug, info, warn, error, off (default info)
  --log-format F           text, or json: one object per line with the job id, request id and
                           W3C traceparent of every line about a job (default text)
  --help, --version

Signals: SIGTERM / SIGINT drain and stop (health turns NOT_SERVING first). SIGHUP reads the
token file and the TLS files again (a bad file is refused and logged; the served ones stay).
Exit codes: 0 stopped cleanly; 2 bad options; 1 failed to start (message on stderr).
)";

struct Flag {
  const char* name;
  std::function<bool(const std::string&)> set;  // false: bad value
  bool is_bool = false;                         // "--name" alone means true
};

std::function<bool(const std::string&)> Bool(bool* out) {
  return [=](const std::string& s) {
    if (s == "true" || s == "1" || s == "yes")
      *out = true;
    else if (s == "false" || s == "0" || s == "no")
      *out = false;
    else
      return false;
    return true;
  };
}

std::function<bool(const std::string&)> Text(std::string* out, bool may_be_empty) {
  return [=](const std::string& s) {
    *out = s;
    return may_be_empty || !s.empty();
  };
}

bool ParseInt(const std::string& s, int64_t lo, int64_t hi, int64_t* out) {
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (s.empty() || *end != '\0' || errno != 0 || v < lo || v > hi) return false;
  *out = v;
  return true;
}

template <typename T>
std::function<bool(const std::string&)> Int(T* out, int64_t lo, int64_t hi) {
  return [=](const std::string& s) {
    int64_t v;
    if (!ParseInt(s, lo, hi, &v)) return false;
    *out = static_cast<T>(v);
    return true;
  };
}

std::string EnvName(const char* flag) {
  std::string e = "DELTAVOL_";
  for (const char* c = flag; *c; ++c) e += *c == '-' ? '_' : static_cast<char>(std::toupper(*c));
  return e;
}

}  // namespace

int main(int argc, char** argv) {
  DaemonOptions o;
  std::string log_level = "info";
  int64_t mesh_cache_mb = static_cast<int64_t>(o.mesh_cache_bytes >> 20);
  const std::vector<Flag> flags = {
      {"listen",
       [&](const std::string& s) {
         o.listen = s;
         return !s.empty();
       }},
      {"data-dir",
       [&](const std::string& s) {
         o.data_dir = s;
         return !s.empty();
       }},
      {"store",
       [&](const std::string& s) {
         o.store = s;
         return true;
       }},
      {"tls-cert", Text(&o.tls_cert, false)},
      {"tls-key", Text(&o.tls_key, false)},
      {"tls-client-ca", Text(&o.tls_client_ca, false)},
      {"token-file", Text(&o.token_file, false)},
      {"allow-insecure", Bool(&o.allow_insecure), true},
      {"health-listen", Text(&o.health_listen, true)},
      {"lease", Int(&o.lease_s, 2, 3600)},
      {"metrics-listen",
       [&](const std::string& s) {
         o.metrics_listen = s;
         return true;
       }},
      {"http-listen",
       [&](const std::string& s) {
         o.http_listen = s;
         return true;
       }},
      {"workers", Int(&o.workers, 1, 256)},
      {"job-threads", Int(&o.job_threads, 0, 1024)},
      {"max-queued", Int(&o.max_queued, 1, 100'000'000)},
      {"max-blob-bytes", Int(&o.max_blob_bytes, 1, INT64_MAX)},
      {"max-store-bytes", Int(&o.max_store_bytes, 0, INT64_MAX)},
      {"store-keep-recent", Int(&o.store_keep_recent_s, 0, 100'000'000)},
      {"max-uploads", Int(&o.max_uploads, 1, 100'000)},
      {"max-uploads-per-client", Int(&o.max_uploads_per_client, 1, 100'000)},
      {"upload-expiry", Int(&o.upload_expiry_s, 0, 100'000'000)},
      {"max-message-bytes", Int(&o.max_message_bytes, 65536, 1 << 30)},
      {"max-attempts", Int(&o.max_attempts, 1, 100)},
      {"job-timeout", Int(&o.job_timeout_s, 1, deltavol::server::kMaxTimeoutSeconds)},
      {"drain-timeout", Int(&o.drain_timeout_s, 0, 100'000)},
      {"mesh-cache-mb", Int(&mesh_cache_mb, 0, 1 << 30)},
      {"max-points", Int(&o.read.max_points, 1, INT64_MAX)},
      {"max-triangles", Int(&o.read.max_triangles, 1, INT64_MAX)},
      {"log-level",
       [&](const std::string& s) {
         log_level = s;
         return true;
       }},
      {"log-format", [&](const std::string& s) { return deltavol::server::SetLogFormat(s); }},
  };
  auto apply = [&](const Flag& f, const std::string& value, const std::string& where) {
    if (f.set(value)) return true;
    std::fprintf(stderr, "deltavold: %s: invalid value '%s' (see --help)\n", where.c_str(),
                 value.c_str());
    return false;
  };
  for (const Flag& f : flags) {
    const std::string env = EnvName(f.name);
    if (const char* v = std::getenv(env.c_str())) {
      if (!apply(f, v, env)) return 2;
    }
  }
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::fputs(kHelp, stdout);
      return 0;
    }
    if (arg == "--version") {
      std::printf("deltavold %s (pipeline %s)\n", DELTAVOL_VERSION,
                  deltavol::pipeline::kPipelineVersion);
      return 0;
    }
    std::string value;
    bool has_value = false;
    if (auto eq = arg.find('='); eq != std::string::npos) {
      value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
      has_value = true;
    }
    const Flag* flag = nullptr;
    for (const Flag& f : flags) {
      if (arg == std::string("--") + f.name) flag = &f;
    }
    if (!flag) {
      std::fprintf(stderr, "deltavold: unknown option '%s' (see --help)\n", argv[i]);
      return 2;
    }
    if (!has_value && flag->is_bool) {
      value = "true";
    } else if (!has_value) {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "deltavold: %s needs a value\n", arg.c_str());
        return 2;
      }
      value = argv[++i];
    }
    if (!apply(*flag, value, arg)) return 2;
  }
  if (!deltavol::server::SetLogLevel(log_level)) {
    std::fprintf(stderr, "deltavold: --log-level: unknown level '%s'\n", log_level.c_str());
    return 2;
  }
  o.mesh_cache_bytes = static_cast<uint64_t>(mesh_cache_mb) << 20;

  deltavol::server::TuneAllocator();
  // Signals are taken synchronously by this thread (sigwait); every other thread, started
  // after this, inherits the blocked mask.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  signal(SIGPIPE, SIG_IGN);

  auto log = deltavol::server::Logger("deltavold");
  auto daemon = deltavol::server::Daemon::Start(o);
  if (!daemon.ok()) {
    log->error("cannot start: {}", daemon.status().ToString());
    return daemon.status().code() == deltavol::StatusCode::kInvalidArgument ? 2 : 1;
  }
  int sig = 0;
  while (sigwait(&set, &sig) == 0 && sig == SIGHUP) {
    log->info("received SIGHUP: reloading the token file and the TLS files");
    (void)(*daemon)->Reload();  // logged; the served ones stay on an error
  }
  log->info("received {}", sig == SIGTERM ? "SIGTERM" : "SIGINT");
  (*daemon)->Shutdown();
  return 0;
}
