// Shared by the commands that talk to deltavold (remote.cc, batch.cc): flags, connection,
// exit codes of jobs, JSON printing, progress display.
#pragma once

#include <google/protobuf/message.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "cli/args.h"
#include "common/status.h"
#include "rpc/client.h"

namespace deltavol::cli {

extern const std::set<std::string> kRemoteValueFlags;  // --server, --deadline, ...
extern const std::set<std::string> kRemoteBoolFlags;   // --tls, --json, --help

// Parses flags (plus the server flags) and at most `max_operands` operands; on --help prints
// `help` and the server options and sets *exit to kExitOk, otherwise *exit = -1.
StatusOr<Args> ParseRemote(const std::vector<std::string>& argv, const char* help,
                           const std::set<std::string>& value_flags,
                           const std::set<std::string>& bool_flags, int* exit,
                           size_t max_operands = 0);
// Client from --server/--deadline/--retries/--tls/--ca-file/--token and $DELTAVOL_SERVER/TOKEN.
StatusOr<std::unique_ptr<client::Client>> Connect(const Args& args);
// As Fail(), with RESOURCE_EXHAUSTED (a queue still full after the retries) as exit code 5.
int FailRemote(const char* command, const Status& status);
// The exit code of a finished job (docs/cli.md).
int JobExit(const v1::Job& job);
std::string ToJson(const google::protobuf::Message& m);  // proto3 JSON, proto field names
void PrintJobSummary(const v1::Job& job);
// A settings JSON file (the same as `deltavol run --config`) into the proto: its keys are the
// proto's field names and its enum words the proto's enum names in lower case.
Status ReadSettingsFile(const std::string& path, v1::PipelineSettings* settings);
// Merges a settings JSON document (`what` names it in errors) into *settings: the keys it sets.
Status MergeSettingsJson(const std::string& json, const std::string& what,
                         v1::PipelineSettings* settings);
// "k=v,k=v" into a label map.
Status ParseLabels(const std::string& text, google::protobuf::Map<std::string, std::string>* out);
// Follows `job` to the end with progress, downloads outputs into --out, prints it; exit code.
int FinishJob(const char* command, client::Client& c, const Args& args, v1::Job job);

// Progress on stderr: a bar redrawn in place on a terminal, one line per change otherwise.
class Progress {
 public:
  // A redrawn bar only when both stdout and stderr are terminals; plain lines otherwise.
  explicit Progress(bool quiet)
      : quiet_(quiet), tty_(isatty(STDOUT_FILENO) == 1 && isatty(STDERR_FILENO) == 1) {}
  ~Progress() { End(); }
  void Bytes(const std::string& what, int64_t done, int64_t total) {
    if (quiet_) return;
    const int pct = total > 0 ? static_cast<int>(100.0 * done / total) : 100;
    if (tty_) {
      std::fprintf(stderr, "\r%-24s [%-30s] %3d%% %8.1f MiB", what.c_str(),
                   std::string(pct * 30 / 100, '=').c_str(), pct, done / 1048576.0);
      open_ = true;
      if (done >= total) End();
    } else if (pct / 25 != last_pct_ / 25 || done >= total) {
      std::fprintf(stderr, "%s: %d%% (%lld of %lld bytes)\n", what.c_str(), pct,
                   static_cast<long long>(done), static_cast<long long>(total));
    }
    last_pct_ = done >= total ? -100 : pct;
  }
  void Job(const v1::Job& job) {
    if (quiet_) return;
    const std::string state = client::StateName(job.state());
    const int pct = static_cast<int>(std::lround(100 * job.progress()));
    if (tty_) {
      std::fprintf(stderr, "\r%-20s %-9s [%-30s] %3d%% %-18s", job.id().c_str(), state.c_str(),
                   std::string(pct * 30 / 100, '=').c_str(), pct, job.stage().c_str());
      open_ = true;
      if (client::IsFinished(job.state())) End();
    } else if (state != last_state_ || job.stage() != last_stage_) {
      std::fprintf(stderr, "%s %s %d%% %s\n", job.id().c_str(), state.c_str(), pct,
                   job.stage().c_str());
    }
    last_state_ = state;
    last_stage_ = job.stage();
  }

 private:
  void End() {
    if (open_) std::fputc('\n', stderr);
    open_ = false;
  }
  bool quiet_, tty_, open_ = false;
  int last_pct_ = -100;
  std::string last_state_, last_stage_;
};

}  // namespace deltavol::cli
