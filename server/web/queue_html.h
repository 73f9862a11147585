// The HTML of the daemon's read-only queue page (deltavold --http-listen, web/queue_page.h):
// self-contained pages (inline CSS, no scripts, no external fetches), escaped throughout.
#pragma once

#include <string>
#include <vector>

#include "deltavol/v1/jobs.pb.h"

namespace deltavol::server {

struct QueueView {
  std::vector<v1::Job> jobs;  // newest first
  std::string state_filter;   // "" = all states, else a JobState name
  std::string label_filter;   // "" or "key=value"
  int refresh_s = 5;          // the page reloads itself (0: never)
  bool more = false;          // older jobs exist beyond the list
  int64_t now_unix_ms = 0;    // for the running jobs' durations
  std::string version;        // daemon and pipeline version, shown in the footer
};

// The queue: one row per job (id, state, stage and progress, priority, labels, created, waited,
// ran, attempt, volume), links to each job's page and report.html; filters by state.
std::string RenderQueue(const QueueView& view);

// One job: its times, inputs, labels, error or warnings, and links to every output.
std::string RenderJob(const v1::Job& job, int64_t now_unix_ms);

// A small page for an error (404, 400, 405, 503).
std::string RenderError(int code, const std::string& message);

}  // namespace deltavol::server
