// deltavold: the delta-volume daemon. See --help.
#include <pthread.h>
#include <signal.h>

#include <CLI/CLI.hpp>
#include <cctype>
#include <cstdio>
#include <memory>
#include <string>

#include "common/log.h"
#include "daemon.h"
#include "pipeline/pipeline.h"
#include "queue/scheduler.h"

namespace {

using deltavol::server::DaemonOptions;

constexpr const char* kDescription =
    R"(The deltavol daemon: scanning stations and MES systems upload reference meshes and scans
(content-addressed, resumable), submit repair jobs, watch them and fetch the delta-volume STLs
and reports over gRPC (proto/deltavol/v1). Jobs are stored durably under --data-dir (SQLite +
on-disk blob store), or in PostgreSQL for several replicas (--store): a job accepted by Submit
survives a crash or a kill and is completed after the restart (or by another replica).

Every option can also be set by an environment variable: DELTAVOL_ + the option's name in upper
case with '-' as '_' (e.g. DELTAVOL_DATA_DIR). Flags override the environment.
)";

constexpr const char* kFooter = R"(
Signals: SIGTERM / SIGINT drain and stop (health turns NOT_SERVING first). SIGHUP reads the
token file and the TLS files again (a bad file is refused and logged; the served ones stay).
Exit codes: 0 stopped cleanly; 2 bad options; 1 failed to start (message on stderr).)";

// Options as "--name VALUE [default]": the environment variable of each follows one rule
// (kDescription), so it is not repeated on every line.
class Formatter : public CLI::Formatter {
 public:
  std::string make_option_opts(const CLI::Option* opt) const override {
    std::string out;
    if (opt->get_type_size() != 0) {
      if (!opt->get_type_name().empty()) out += " " + get_label(opt->get_type_name());
      if (!opt->get_default_str().empty()) out += " [" + opt->get_default_str() + "]";
    }
    return out;
  }
};

std::string EnvName(const std::string& flag) {
  std::string e = "DELTAVOL_";
  for (char c : flag) e += c == '-' ? '_' : static_cast<char>(std::toupper(c));
  return e;
}

const CLI::Validator kNonEmpty(
    [](std::string& s) { return s.empty() ? std::string("must not be empty") : std::string(); }, "",
    "NONEMPTY");

// Adds --name (and its environment variable) bound to *value, its default shown in --help.
template <typename T>
CLI::Option* Add(CLI::App& app, const std::string& name, T* value, const std::string& label,
                 const std::string& doc) {
  return app.add_option("--" + name, *value, doc)
      ->type_name(label)
      ->envname(EnvName(name))
      ->capture_default_str()
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
}

// A range check whose bounds the error names but --help does not (the doc says what matters).
template <typename T>
CLI::Validator Within(T lo, T hi) {
  return CLI::Range(lo, hi).description("");
}

// Where and how deltavold serves, and where it keeps its jobs.
void AddServingOptions(CLI::App& app, DaemonOptions& o) {
  Add(app, "listen", &o.listen, "HOST:PORT", "address to serve on (port 0 = any free)")
      ->check(kNonEmpty);
  Add(app, "tls-cert", &o.tls_cert, "PEM",
      "serve --listen with TLS: the certificate chain (server first)");
  Add(app, "tls-key", &o.tls_key, "PEM", "... and its private key (unencrypted; chmod 600)");
  Add(app, "tls-client-ca", &o.tls_client_ca, "PEM",
      "require client certificates signed by this CA (mTLS)");
  Add(app, "token-file", &o.token_file, "PATH",
      "bearer tokens with roles submit, read, admin (hashes only:\n'<name> <role> "
      "sha256:<hex>' a line; scripts/new-token.sh);\nwithout it every caller is an admin "
      "(docs/security.md)");
  app.add_flag("--allow-insecure", o.allow_insecure,
               "serve a non-loopback --listen without TLS or without tokens, and a\n"
               "non-loopback --http-listen (no login); refused otherwise")
      ->envname(EnvName("allow-insecure"));
  Add(app, "health-listen", &o.health_listen, "HOST:PORT",
      "grpc.health.v1 only, in plaintext (Kubernetes gRPC probes, which\ncannot do TLS); "
      "default: not served (health is on --listen too)");
  Add(app, "data-dir", &o.data_dir, "DIR",
      "jobs database and blob store; one daemon per directory, on a local\ndisk (with --store "
      "postgres://...: the blobs only, one directory that\nevery replica mounts)")
      ->check(kNonEmpty);
  Add(app, "store", &o.store, "S",
      "job store: sqlite (default, in --data-dir), sqlite:PATH, or\npostgres://user@host:port/db "
      "(libpq URI) shared by several daemons\n(docs/scale-out.md)");
  Add(app, "metrics-listen", &o.metrics_listen, "HOST:PORT",
      "serve Prometheus metrics at http://HOST:PORT/metrics\n(docs/observability.md; default: "
      "not served)");
  Add(app, "http-listen", &o.http_listen, "HOST:PORT",
      "serve the read-only queue page at http://HOST:PORT/ (jobs, states,\nprogress, links to "
      "outputs; no authentication: a trusted address;\ndocs/observability.md; default: not "
      "served)");
  Add(app, "lease", &o.lease_s, "S",
      "with a shared store: seconds a running job stays claimed without a\nrenewal (every 0.5 "
      "s) before another replica takes it")
      ->check(Within(2, 3600));
}

// Workers, queue, upload and input limits, logs; `log_level`, `log_format` and `mesh_cache_mb`
// are applied by main.
void AddLimitOptions(CLI::App& app, DaemonOptions& o, std::string* log_level,
                     std::string* log_format, int64_t* mesh_cache_mb) {
  Add(app, "workers", &o.workers, "N", "jobs running at once")->check(Within(1, 256));
  Add(app, "job-threads", &o.job_threads, "N",
      "threads per job (0 = all cores; each job runs in its own TBB arena)")
      ->check(Within(0, 1024));
  Add(app, "max-queued", &o.max_queued, "N",
      "queued jobs beyond which Submit fails RESOURCE_EXHAUSTED with\nRetryInfo")
      ->check(Within(int64_t{1}, int64_t{100'000'000}));
  Add(app, "max-blob-bytes", &o.max_blob_bytes, "N", "largest accepted blob")
      ->check(Within(int64_t{1}, INT64_MAX));
  Add(app, "max-store-bytes", &o.max_store_bytes, "N",
      "disk budget of the blob store, blobs and partial uploads (0 = none):\nthe least recently "
      "used blobs that no queued or running job needs are\nremoved to make room; beyond, "
      "RESOURCE_EXHAUSTED")
      ->check(Within(int64_t{0}, INT64_MAX));
  Add(app, "store-keep-recent", &o.store_keep_recent_s, "S",
      "never remove a blob used (uploaded, looked up, read) in the last S\nseconds")
      ->check(Within(int64_t{0}, int64_t{100'000'000}));
  Add(app, "max-uploads", &o.max_uploads, "N",
      "upload streams open at once; beyond, RESOURCE_EXHAUSTED with RetryInfo")
      ->check(Within(1, 100'000));
  Add(app, "max-uploads-per-client", &o.max_uploads_per_client, "N", "the same per client address")
      ->check(Within(1, 100'000));
  Add(app, "upload-expiry", &o.upload_expiry_s, "S",
      "remove partial uploads not written for S seconds, at start and then\nevery S/4 (at most "
      "hourly); 0 keeps them")
      ->check(Within(int64_t{0}, int64_t{100'000'000}));
  Add(app, "max-message-bytes", &o.max_message_bytes, "N",
      "gRPC receive limit (uploads use 1 MiB chunks)")
      ->check(Within(int64_t{65536}, int64_t{1} << 30));
  Add(app, "max-attempts", &o.max_attempts, "N",
      "attempts per job: daemon crashes mid-job and transient errors count;\nthen the job "
      "fails with the last error")
      ->check(Within(1, 100));
  Add(app, "job-timeout", &o.job_timeout_s, "S", "default per-job time limit in seconds")
      ->check(Within(int64_t{1}, int64_t{deltavol::server::kMaxTimeoutSeconds}));
  Add(app, "drain-timeout", &o.drain_timeout_s, "S",
      "on SIGTERM/SIGINT, seconds to let running jobs finish before they\nare cancelled and "
      "queued again")
      ->check(Within(int64_t{0}, int64_t{100'000}));
  Add(app, "mesh-cache-mb", mesh_cache_mb, "N", "memory for cached reference-mesh BVHs (0 = off)")
      ->check(Within(int64_t{0}, int64_t{1} << 30));
  Add(app, "max-points", &o.read.max_points, "N", "largest scan accepted by the parsers")
      ->check(Within(uint64_t{1}, uint64_t{INT64_MAX}));
  Add(app, "max-triangles", &o.read.max_triangles, "N",
      "largest mesh accepted by the parsers, counted after polygons are\nsplit into triangles")
      ->check(Within(uint64_t{1}, uint64_t{INT64_MAX}));
  Add(app, "log-level", log_level, "L", "trace, debug, info, warn, error, off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}).description(""));
  Add(app, "log-format", log_format, "F",
      "text, or json: one object per line with the job id, request id and\nW3C traceparent of "
      "every line about a job")
      ->check(CLI::IsMember({"text", "json"}).description(""));
}

}  // namespace

int main(int argc, char** argv) {
  DaemonOptions o;
  std::string log_level = "info", log_format = "text";
  int64_t mesh_cache_mb = static_cast<int64_t>(o.mesh_cache_bytes >> 20);
  CLI::App app(kDescription, "deltavold");
  app.formatter(std::make_shared<Formatter>());
  app.get_formatter()->column_width(30);
  app.footer(kFooter);
  app.set_version_flag("--version", std::string("deltavold ") + DELTAVOL_VERSION + " (pipeline " +
                                        deltavol::pipeline::kPipelineVersion + ")");
  AddServingOptions(app, o);
  AddLimitOptions(app, o, &log_level, &log_format, &mesh_cache_mb);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);  // --help on stdout, exit 0
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ExtrasError&) {
    for (const std::string& arg : app.remaining()) {
      std::fprintf(stderr, "deltavold: %s '%s' (see --help)\n",
                   arg.size() > 1 && arg[0] == '-' ? "unknown option" : "unexpected operand",
                   arg.c_str());
    }
    return 2;
  } catch (const CLI::ParseError& e) {
    // "--workers: Value 0 not in range 1 to 256": the value may come from the environment.
    const std::string what = e.what();
    const size_t colon = what.find(':');
    const std::string env = what.rfind("--", 0) == 0 && colon != std::string::npos
                                ? EnvName(what.substr(2, colon - 2))
                                : std::string();
    std::fprintf(stderr, "deltavold: %s%s (see --help)\n", what.c_str(),
                 env.empty() ? "" : (" (the flag, or $" + env + ")").c_str());
    return 2;
  }
  if (!deltavol::server::SetLogLevel(log_level) || !deltavol::server::SetLogFormat(log_format)) {
    std::fprintf(stderr, "deltavold: --log-level or --log-format not understood\n");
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
