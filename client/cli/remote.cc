// Commands that talk to deltavold: submit, watch, get, fetch, cancel, list, health,
// capabilities. Results on stdout (a human summary, or one JSON document with --json); progress
// and logs on stderr (a redrawn bar on a terminal, plain lines otherwise).
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/inputs.h"
#include "cli/remote_common.h"
#include "cli/settings_flags.h"
#include "common/json_writer.h"
#include "io/file_buffer.h"
#include "io/read_settings.h"
#include "rpc/client.h"

namespace deltavol::cli {
namespace {
StatusOr<v1::SubmitRequest> BuildRequest(const Args& args) {
  v1::SubmitRequest req;
  // The engine's reader and checks first (the same messages as `run`, before any upload); then
  // the same documents as the proto's settings (only the keys they set: the rest stays the
  // server's default).
  DELTAVOL_RETURN_IF_ERROR(SettingsFromFlags(args).status());
  if (auto config = args.Get("config")) {
    DELTAVOL_RETURN_IF_ERROR(ReadSettingsFile(*config, req.mutable_settings()));
  }
  DELTAVOL_ASSIGN_OR_RETURN(const std::string flags, SettingsFlagsJson(args));
  DELTAVOL_RETURN_IF_ERROR(MergeSettingsJson(flags, "the flags", req.mutable_settings()));
  if (auto t = args.Get("initial-transform")) {
    DELTAVOL_ASSIGN_OR_RETURN(std::vector<double> v, ParseNumberList(*t, "initial-transform"));
    for (double x : v) req.add_initial_transform(x);
  }
  if (auto p = args.Get("priority")) {
    char* end = nullptr;
    const long v = std::strtol(p->c_str(), &end, 10);
    if (p->empty() || *end != '\0') return InvalidArgumentError("--priority: not an integer");
    req.set_priority(static_cast<int32_t>(std::clamp<long>(v, -1000, 1000)));
  }
  if (auto labels = args.Get("labels")) {
    DELTAVOL_RETURN_IF_ERROR(ParseLabels(*labels, req.mutable_labels()));
  }
  if (auto r = args.Get("request-id")) req.set_request_id(*r);
  DELTAVOL_ASSIGN_OR_RETURN(uint64_t timeout, args.GetUint("timeout", 0));
  req.set_timeout_seconds(static_cast<int64_t>(std::min<uint64_t>(timeout, 1ull << 40)));
  req.set_skip_cache_lookup(args.Has("skip-cache"));
  if (auto f = args.Get("mesh-format")) req.set_mesh_format(*f);
  if (auto f = args.Get("scan-format")) req.set_scan_format(*f);
  return req;
}

StatusOr<std::string> OneId(const Args& args, const char* command) {
  if (args.positional().size() != 1) {
    return InvalidArgumentError(std::string("usage: deltavol ") + command + " JOB_ID (see --help)");
  }
  return args.positional()[0];
}

}  // namespace

int RunSubmit(const std::vector<std::string>& argv) {
  constexpr const char* kHelp =
      R"(Usage: deltavol submit --mesh REF --scan SCAN [--wait [--out DIR]] [options]

Uploads the reference mesh and the scan to deltavold (only what the server does not already
hold: a reference mesh is uploaded once for all its scans; interrupted uploads resume), queues a
repair job and prints its id. With --wait, shows the job's progress until it finishes and, with
--out, downloads delta.stl, region-<k>.stl, excess-<k>.stl and report.json into DIR.

Job options:
  --mesh FILE, --scan FILE   inputs (required); --mesh-format / --scan-format to force a format
  --config FILE              settings JSON, the same file as 'deltavol run --config'
  --threshold-mm X, --offset M, --construction C, --registration M, --output-frame F,
  --outputs LIST, --density-g-cm3 X, --no-register,
  --initial-transform M, --threads N     as for 'deltavol run'
  --priority N               higher runs first, FIFO within a priority; [-100, 100] (default 0)
  --labels k=v[,k=v...]      e.g. part_id=P-1234,station=scan-2,order=4711
  --request-id ID            makes retries idempotent: the same id returns the same job
  --timeout S                job time limit in seconds (default: the server's)
  --skip-cache               run even if an identical job already succeeded
  --wait                     follow the job to the end; exit code from its final state
  --out DIR                  with --wait: download the outputs here
)";
  int exit;
  auto args = ParseRemote(
      argv, kHelp,
      Union(kSettingsValueFlags, {"mesh", "scan", "mesh-format", "scan-format", "initial-transform",
                                  "priority", "labels", "request-id", "timeout", "out"}),
      Union(kSettingsBoolFlags, {"skip-cache", "wait"}), &exit);
  if (!args.ok()) return Fail("submit", args.status());
  if (exit >= 0) return exit;
  const auto mesh_path = args->Get("mesh");
  const auto scan_path = args->Get("scan");
  if (!mesh_path || !scan_path) {
    return Fail("submit", InvalidArgumentError("--mesh and --scan are required (see --help)"));
  }
  if (args->Has("out") && !args->Has("wait")) {
    return Fail("submit", InvalidArgumentError("--out needs --wait"));
  }
  auto req = BuildRequest(*args);
  if (!req.ok()) return Fail("submit", req.status());
  auto c = Connect(*args);
  if (!c.ok()) return Fail("submit", c.status());
  const io::ReadSettings limits;
  Progress progress(args->Has("json"));
  for (const auto& [path, name, digest] :
       {std::tuple{*mesh_path, req->mutable_mesh_name(), req->mutable_mesh()},
        std::tuple{*scan_path, req->mutable_scan_name(), req->mutable_scan()}}) {
    auto data = io::ReadFile(path, limits.max_file_bytes);
    if (!data.ok()) return Fail("submit", data.status());
    bool uploaded = false;
    const std::string label = "upload " + path.substr(path.find_last_of('/') + 1);
    auto d = (*c)->Upload(
        data->view(), [&](int64_t done, int64_t total) { progress.Bytes(label, done, total); },
        &uploaded);
    if (!d.ok()) return FailRemote("submit", d.status());
    *name = path.substr(path.find_last_of('/') + 1);
    *digest = *d;
    if (!uploaded && !args->Has("json")) {
      std::fprintf(stderr, "%s: already on the server\n", path.c_str());
    }
  }
  auto job = (*c)->Submit(*req);
  if (!job.ok()) return FailRemote("submit", job.status());
  if (!args->Has("wait")) {
    if (args->Has("json")) {
      std::fputs(ToJson(*job).c_str(), stdout);
    } else {
      PrintJobSummary(*job);
    }
    return kExitOk;
  }
  return FinishJob("submit", **c, *args, *job);
}

int RunWatch(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv,
                          "Usage: deltavol watch JOB_ID [--out DIR]\n\nFollows a job to the "
                          "end (re-attaching after a server restart); with --out downloads its "
                          "outputs. Exit code from the job's final state.\n",
                          {"out"}, {}, &exit, 1);
  if (!args.ok()) return Fail("watch", args.status());
  if (exit >= 0) return exit;
  auto id = OneId(*args, "watch");
  if (!id.ok()) return Fail("watch", id.status());
  auto c = Connect(*args);
  if (!c.ok()) return Fail("watch", c.status());
  auto job = (*c)->Get(*id);
  if (!job.ok()) return FailRemote("watch", job.status());
  return FinishJob("watch", **c, *args, *job);
}

int RunGet(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv,
                          "Usage: deltavol get JOB_ID\n\nPrints a job: state, stage, result "
                          "summary or error (with --json: the whole Job, report included).\n",
                          {}, {}, &exit, 1);
  if (!args.ok()) return Fail("get", args.status());
  if (exit >= 0) return exit;
  auto id = OneId(*args, "get");
  if (!id.ok()) return Fail("get", id.status());
  auto c = Connect(*args);
  if (!c.ok()) return Fail("get", c.status());
  auto job = (*c)->Get(*id);
  if (!job.ok()) return FailRemote("get", job.status());
  if (args->Has("json")) {
    std::fputs(ToJson(*job).c_str(), stdout);
  } else {
    PrintJobSummary(*job);
  }
  return kExitOk;
}

int RunFetch(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv,
                          "Usage: deltavol fetch JOB_ID --out DIR\n\nDownloads the outputs "
                          "of a succeeded job (each verified against its digest). Another job: "
                          "the exit code of its final state, 2 while it runs.\n",
                          {"out"}, {}, &exit, 1);
  if (!args.ok()) return Fail("fetch", args.status());
  if (exit >= 0) return exit;
  auto id = OneId(*args, "fetch");
  if (!id.ok()) return Fail("fetch", id.status());
  const auto out = args->Get("out");
  if (!out) return Fail("fetch", InvalidArgumentError("--out is required"));
  auto c = Connect(*args);
  if (!c.ok()) return Fail("fetch", c.status());
  auto job = (*c)->Get(*id);
  if (!job.ok()) return FailRemote("fetch", job.status());
  if (job->state() != v1::SUCCEEDED) {
    // No outputs: the code of the job's final state (4 cancelled, 3 / 2 / 5 / 1 as it failed),
    // 2 when it has not finished.
    const bool finished = job->state() == v1::CANCELLED || job->state() == v1::FAILED;
    std::fprintf(stderr, "deltavol fetch: job %s is %s: it has no outputs%s%s\n", job->id().c_str(),
                 client::StateName(job->state()).c_str(),
                 finished ? "" : " yet (deltavol watch follows it)",
                 job->state() == v1::FAILED ? (": " + job->error().message()).c_str() : "");
    return finished ? JobExit(*job) : kExitBadInput;
  }
  auto files = (*c)->FetchOutputs(*job, *out);
  if (!files.ok()) return FailRemote("fetch", files.status());
  if (args->Has("json")) {
    JsonWriter w(0);
    w.BeginObject();
    w.Field("job", job->id());
    w.Key("files");
    w.BeginArray();
    for (const auto& f : *files) w.String(f);
    w.EndArray();
    w.EndObject();
    std::printf("%s\n", w.str().c_str());
  } else {
    for (const auto& f : *files) std::printf("%s\n", f.c_str());
  }
  return kExitOk;
}

int RunCancel(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv,
                          "Usage: deltavol cancel JOB_ID\n\nCancels a queued job at once, a "
                          "running one within a second; a finished job is left as it is.\n",
                          {}, {}, &exit, 1);
  if (!args.ok()) return Fail("cancel", args.status());
  if (exit >= 0) return exit;
  auto id = OneId(*args, "cancel");
  if (!id.ok()) return Fail("cancel", id.status());
  auto c = Connect(*args);
  if (!c.ok()) return Fail("cancel", c.status());
  auto job = (*c)->Cancel(*id);
  if (!job.ok()) return FailRemote("cancel", job.status());
  if (args->Has("json")) {
    std::fputs(ToJson(*job).c_str(), stdout);
  } else {
    PrintJobSummary(*job);
  }
  return kExitOk;
}

int RunList(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(
      argv,
      R"(Usage: deltavol list [--state S[,S...]] [--labels k=v[,...]] [--limit N] [--page-token T]

Lists jobs, newest first. States: QUEUED RUNNING SUCCEEDED FAILED CANCELLED.
)",
      {"state", "labels", "limit", "page-token"}, {}, &exit);
  if (!args.ok()) return Fail("list", args.status());
  if (exit >= 0) return exit;
  v1::ListJobsRequest req;
  if (auto states = args->Get("state")) {
    size_t start = 0;
    while (start < states->size()) {
      const size_t comma = std::min(states->find(',', start), states->size());
      std::string name = states->substr(start, comma - start);
      for (char& ch : name) ch = static_cast<char>(std::toupper(ch));
      v1::JobState s;
      if (!v1::JobState_Parse(name, &s) || s == v1::JOB_STATE_UNSPECIFIED) {
        return Fail("list", InvalidArgumentError("--state: unknown state '" + name + "'"));
      }
      req.add_states(s);
      start = comma + 1;
    }
  }
  auto limit = args->GetUint("limit", 50);
  if (!limit.ok()) return Fail("list", limit.status());
  req.set_page_size(static_cast<int32_t>(std::min<uint64_t>(*limit, 1000)));
  if (auto t = args->Get("page-token")) req.set_page_token(*t);
  if (auto labels = args->Get("labels")) {
    if (Status st = ParseLabels(*labels, req.mutable_labels()); !st.ok()) return Fail("list", st);
  }
  auto c = Connect(*args);
  if (!c.ok()) return Fail("list", c.status());
  auto resp = (*c)->List(req);
  if (!resp.ok()) return FailRemote("list", resp.status());
  if (args->Has("json")) {
    std::fputs(ToJson(*resp).c_str(), stdout);
    return kExitOk;
  }
  for (const auto& job : resp->jobs()) PrintJobSummary(job);
  if (!resp->next_page_token().empty()) {
    std::printf("more: --page-token %s\n", resp->next_page_token().c_str());
  }
  return kExitOk;
}

int RunHealth(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv,
                          "Usage: deltavol health\n\nAsks the server's grpc.health.v1 "
                          "service; exit 0 when SERVING, 5 otherwise.\n",
                          {}, {}, &exit);
  if (!args.ok()) return Fail("health", args.status());
  if (exit >= 0) return exit;
  auto c = Connect(*args);
  if (!c.ok()) return Fail("health", c.status());
  auto status = (*c)->Health();
  if (!status.ok()) return FailRemote("health", status.status());
  if (args->Has("json")) {
    JsonWriter w(0);
    w.BeginObject();
    w.Field("status", *status);
    w.EndObject();
    std::printf("%s\n", w.str().c_str());
  } else {
    std::printf("%s\n", status->c_str());
  }
  return *status == "SERVING" ? kExitOk : kExitUnavailable;
}

int RunCapabilities(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv,
                          "Usage: deltavol capabilities\n\nPrints the server's versions, "
                          "limits and formats.\n",
                          {}, {}, &exit);
  if (!args.ok()) return Fail("capabilities", args.status());
  if (exit >= 0) return exit;
  auto c = Connect(*args);
  if (!c.ok()) return Fail("capabilities", c.status());
  auto caps = (*c)->Capabilities();
  if (!caps.ok()) return FailRemote("capabilities", caps.status());
  std::fputs(ToJson(*caps).c_str(), stdout);
  return kExitOk;
}

}  // namespace deltavol::cli
