// Named spdlog loggers of the daemon ("deltavold", "scheduler", "executor", "cas", "jobs"), all
// writing to one stderr sink with one pattern and level. Every line about a job names the job id
// first: "job j-0123456789abcdef: ...".
//
// Two formats (SetLogFormat): "text", one line of "<time> <level> [<logger>] <message>"; "json",
// one JSON object per line (docs/observability.md):
//   {"time": "2026-12-22T09:30:00.123Z", "level": "info", "logger": "scheduler",
//    "message": "job j-...: running (attempt 1)", "job_id": "j-...", "request_id": "...",
//    "traceparent": "00-...-...-01", "trace_id": "..."}
// The job fields come from the LogScope the logging thread is in (none: the fields are absent).
#pragma once

#include <spdlog/spdlog.h>

#include <memory>
#include <string>

namespace deltavol::server {

// The logger `name`, created on first use with the shared sink.
std::shared_ptr<spdlog::logger> Logger(const std::string& name);

// Sets the level of every daemon logger ("trace", "debug", "info", "warn", "error", "off").
// Returns false for an unknown level name.
bool SetLogLevel(const std::string& level);

// "text" or "json"; false for another name.
bool SetLogFormat(const std::string& format);

// What a log line is about: a job and the request that made it (proto/trace/trace_context.h).
struct LogFields {
  std::string job_id;
  std::string request_id;
  std::string traceparent;
};

// Lines this thread logs while the scope lives carry `fields` (scopes nest; the innermost wins).
class LogScope {
 public:
  explicit LogScope(LogFields fields);
  ~LogScope();
  LogScope(const LogScope&) = delete;
  LogScope& operator=(const LogScope&) = delete;

 private:
  const LogFields* previous_;
  LogFields fields_;
};

}  // namespace deltavol::server
