#include "cli/remote_common.h"

#include <google/protobuf/util/json_util.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include "cli/commands.h"
#include "cli/inputs.h"
#include "io/file_buffer.h"

namespace deltavol::cli {
namespace {

// Ctrl-C (or SIGTERM) while following a job stops following it, not the job: the handler prints
// how to re-attach (prepared before, write(2) is async-signal-safe) and exits with 4.
char g_detach_hint[512];
size_t g_detach_hint_len = 0;
extern "C" void OnDetachSignal(int) {
  if (write(STDERR_FILENO, g_detach_hint, g_detach_hint_len) < 0) {
  }
  _exit(kExitCancelled);
}

constexpr const char* kRemoteOptions = R"(
Server options (every remote command):
  --server HOST:PORT   deltavold address (default $DELTAVOL_SERVER or 127.0.0.1:50051)
  --deadline S         per-call deadline in seconds (default 30)
  --retries N          retries with exponential backoff on UNAVAILABLE and on a full queue
                       (RESOURCE_EXHAUSTED with RetryInfo); default 6
  --tls                TLS with the system roots (or --ca-file PEM)
  --ca-file PEM        TLS, trusting this CA bundle for the server's certificate
  --tls-server-name N  the name the server's certificate must carry (default: --server's host)
  --client-cert PEM    mTLS: this client's certificate chain (with --client-key)
  --client-key PEM     ... and its private key
  --token T            bearer token (default $DELTAVOL_TOKEN); needs --tls
  --json               one JSON document on stdout (proto3 JSON of the job / response)
Every call sends an x-request-id (--request-id, else a random one) and a W3C traceparent
($TRACEPARENT, else a new trace); the daemon logs both on every line about the job.

Exit codes:
  0  success (for a waited job: it SUCCEEDED)
  1  internal error
  2  bad arguments or bad input; a job that FAILED on its input
  3  the scan does not match the part
  4  cancelled (the job; or this command by SIGINT / SIGTERM while it follows a job, which goes
     on on the server: the message says how to re-attach)
  5  server unavailable, overloaded or too slow after the retries; a job that timed out
  6  refused by the server: no valid token (UNAUTHENTICATED) or its role may not
     (PERMISSION_DENIED)
)";

}  // namespace

const std::set<std::string> kRemoteValueFlags = {"server",      "deadline",  "retries",
                                                 "ca-file",     "token",     "tls-server-name",
                                                 "client-cert", "client-key"};
const std::set<std::string> kRemoteBoolFlags = {"tls", "json", "help"};

int FailRemote(const char* command, const Status& st) {
  if (st.code() == StatusCode::kResourceExhausted) {
    std::fprintf(stderr, "deltavol %s: %s\n", command, st.message().c_str());
    return kExitUnavailable;
  }
  return Fail(command, st);
}

StatusOr<std::unique_ptr<client::Client>> Connect(const Args& args) {
  client::ClientOptions o;
  if (const char* env = std::getenv("DELTAVOL_SERVER")) o.server = env;
  if (const char* env = std::getenv("DELTAVOL_TOKEN")) o.token = env;
  // A calling process's trace (the OpenTelemetry convention for passing one to a child).
  if (const char* env = std::getenv("TRACEPARENT")) o.traceparent = env;
  if (auto v = args.Get("request-id")) o.request_id = *v;
  if (auto v = args.Get("server")) o.server = *v;
  if (auto v = args.Get("token")) o.token = *v;
  if (auto v = args.Get("ca-file")) o.ca_file = *v;
  if (auto v = args.Get("tls-server-name")) o.tls_server_name = *v;
  if (auto v = args.Get("client-cert")) o.client_cert_file = *v;
  if (auto v = args.Get("client-key")) o.client_key_file = *v;
  o.tls = args.Has("tls") || args.Has("ca-file") || args.Has("client-cert") ||
          args.Has("tls-server-name");
  DELTAVOL_ASSIGN_OR_RETURN(o.deadline_s, args.GetDouble("deadline", o.deadline_s));
  DELTAVOL_ASSIGN_OR_RETURN(uint64_t retries, args.GetUint("retries", o.max_retries));
  o.max_retries = static_cast<int>(std::min<uint64_t>(retries, 100));
  return client::Client::Connect(o);
}

std::string ToJson(const google::protobuf::Message& m) {
  google::protobuf::util::JsonPrintOptions opts;
  opts.preserve_proto_field_names = true;
  opts.add_whitespace = true;
  std::string out;
  (void)google::protobuf::util::MessageToJsonString(m, &out, opts);
  return out;
}

// Exit code of a finished job.
int JobExit(const v1::Job& job) {
  switch (job.state()) {
    case v1::SUCCEEDED:
      return kExitOk;
    case v1::CANCELLED:
      return kExitCancelled;
    case v1::FAILED: {
      const auto code = static_cast<StatusCode>(job.error().code());
      if (code == StatusCode::kDeadlineExceeded) return kExitUnavailable;
      if (code == StatusCode::kFailedPrecondition) return kExitMismatch;
      if (code == StatusCode::kInvalidArgument || code == StatusCode::kNotFound ||
          code == StatusCode::kOutOfRange) {
        return kExitBadInput;
      }
      return kExitFailure;
    }
    default:
      return kExitFailure;
  }
}

void PrintJobSummary(const v1::Job& job) {
  std::printf("%s  %s", job.id().c_str(), client::StateName(job.state()).c_str());
  if (job.state() == v1::RUNNING)
    std::printf("  %s %.0f%%", job.stage().c_str(), 100 * job.progress());
  if (job.cached()) std::printf("  (cached result of %s)", job.cached_from().c_str());
  std::printf("\n");
  if (job.state() == v1::SUCCEEDED) {
    const auto& r = job.result();
    std::printf(
        "  delta volume %.4f mm^3 in %d region(s); excess %.4f mm^3 in %d region(s); "
        "registration RMS %.4f mm\n",
        r.total_volume_mm3(), r.regions(), r.total_excess_volume_mm3(), r.excess_regions(),
        r.registration_rms_mm());
    for (const auto& w : r.warnings()) std::printf("  warning: %s\n", w.c_str());
  }
  if (job.has_error() && job.error().code() != 0) {
    std::printf("  error: %s: %s\n", StatusCodeName(static_cast<StatusCode>(job.error().code())),
                job.error().message().c_str());
  }
}

Status MergeSettingsJson(const std::string& json, const std::string& what,
                         v1::PipelineSettings* settings) {
  google::protobuf::util::JsonParseOptions opts;
  opts.case_insensitive_enum_parsing = true;  // "robust" in settings JSON = ROBUST
  v1::PipelineSettings parsed;
  const auto st = google::protobuf::util::JsonStringToMessage(json, &parsed, opts);
  if (!st.ok()) return InvalidArgumentError(what + ": " + std::string(st.message()));
  settings->MergeFrom(parsed);
  return OkStatus();
}

Status ReadSettingsFile(const std::string& path, v1::PipelineSettings* settings) {
  DELTAVOL_ASSIGN_OR_RETURN(io::FileContents text, io::ReadFile(path, 64u << 20));
  return MergeSettingsJson(std::string(text.view()), path, settings);
}

Status ParseLabels(const std::string& text, google::protobuf::Map<std::string, std::string>* out) {
  size_t start = 0;
  while (start < text.size()) {
    const size_t comma = std::min(text.find(',', start), text.size());
    const std::string kv = text.substr(start, comma - start);
    const size_t eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) {
      return InvalidArgumentError("labels: '" + kv + "' is not key=value");
    }
    (*out)[kv.substr(0, eq)] = kv.substr(eq + 1);
    start = comma + 1;
  }
  return OkStatus();
}

// Watches `job` to the end (with progress), downloads outputs into --out when given, prints.
int FinishJob(const char* command, client::Client& c, const Args& args, v1::Job job) {
  const bool json = args.Has("json");
  Progress progress(false);
  if (!client::IsFinished(job.state())) {
    const int n = std::snprintf(g_detach_hint, sizeof g_detach_hint,
                                "\n%s: interrupted; job %s goes on on the server: re-attach with "
                                "`deltavol watch %s`, or stop it with `deltavol cancel %s`\n",
                                command, job.id().c_str(), job.id().c_str(), job.id().c_str());
    g_detach_hint_len = n > 0 ? std::min<size_t>(n, sizeof g_detach_hint - 1) : 0;
    std::signal(SIGINT, OnDetachSignal);
    std::signal(SIGTERM, OnDetachSignal);
    auto done = c.Watch(job.id(), [&](const v1::Job& j) { progress.Job(j); });
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    if (!done.ok()) return FailRemote(command, done.status());
    job = *done;
  } else {
    progress.Job(job);
  }
  if (auto out = args.Get("out"); out && job.state() == v1::SUCCEEDED) {
    auto files = c.FetchOutputs(job, *out);
    if (!files.ok()) return FailRemote(command, files.status());
    if (!json) std::fprintf(stderr, "wrote %zu file(s) to %s\n", files->size(), out->c_str());
  }
  if (json) {
    std::fputs(ToJson(job).c_str(), stdout);
  } else {
    PrintJobSummary(job);
  }
  return JobExit(job);
}

// Parses flags; on --help prints `help` + the server options and returns kExitOk in *exit.
StatusOr<Args> ParseRemote(const std::vector<std::string>& argv, const char* help,
                           const std::set<std::string>& value_flags,
                           const std::set<std::string>& bool_flags, int* exit,
                           size_t max_operands) {
  *exit = -1;
  DELTAVOL_ASSIGN_OR_RETURN(Args args,
                            Args::Parse(argv, Union(value_flags, kRemoteValueFlags),
                                        Union(bool_flags, kRemoteBoolFlags), max_operands));
  if (args.Has("help")) {
    std::fputs(help, stdout);
    std::fputs(kRemoteOptions, stdout);
    *exit = kExitOk;
  }
  return args;
}

}  // namespace deltavol::cli
