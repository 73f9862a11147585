// `deltavol batch manifest.csv`: a multi-part repair queue. Submits one job per row (uploading
// each distinct file once), follows them all with one overall progress line, optionally
// downloads every part's outputs, and writes a summary table (CSV or JSON).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <thread>

#include "cli/commands.h"
#include "cli/inputs.h"
#include "cli/remote_common.h"
#include "common/json_writer.h"
#include "digest/digest.h"
#include "io/file_buffer.h"
#include "io/read_settings.h"
#include "pipeline/settings_json.h"

namespace deltavol::cli {
namespace {

constexpr const char* kHelp =
    R"(Usage: deltavol batch MANIFEST.csv [--out DIR] [--summary FILE] [options]

Submits one repair job per manifest row to deltavold, uploading each distinct mesh and scan once
(a reference mesh shared by many rows is sent once, and not at all if the server has it), follows
all jobs with an overall progress line, downloads each part's outputs into DIR/<part_id>/ with
--out, and writes a summary of every part: state, delta volume, regions, excess volume,
registration RMS, cached, error.

Manifest: CSV with a header row naming the columns (any order); '#' lines and blank lines are
skipped; fields may be double-quoted. Paths are relative to the manifest's directory.
  mesh       reference mesh file (required)
  scan       scan file (required)
  part_id    label of the part (default: row-<n>); also the folder under --out
  priority   integer in [-100, 100] (default 0)
  settings   settings JSON file as for 'deltavol run --config' (default: none)
Example:
  mesh,scan,part_id,priority,settings
  cad/flange.stl,scans/flange-0412.ply,FL-0412,0,
  cad/flange.stl,scans/flange-0413.ply,FL-0413,5,fine.json

Options:
  --out DIR        download every succeeded part's outputs into DIR/<part_id>/
  --summary FILE   write the summary as CSV (.csv) or JSON (.json); default DIR/summary.csv with
                   --out, else the table on stdout
  --labels k=v,... labels added to every job (each job also gets part_id and batch=<manifest>)
  --poll S         seconds between status polls (default 0.5)
Re-running the same manifest returns the same jobs (request ids derive from the manifest's
content and the row), so an interrupted batch can simply be started again.
Exit code: 0 when every part succeeded, else the code of the first part (in manifest order)
that did not (as for 'deltavol submit --wait').
)";

struct Row {
  int line = 0;
  std::string mesh, scan, part_id, settings;
  int priority = 0;
};

// One CSV record (RFC 4180 quoting, no embedded newlines).
StatusOr<std::vector<std::string>> SplitCsv(const std::string& line, int lineno) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        out.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        out.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.emplace_back();
    } else if (c != '\r') {
      out.back() += c;
    }
  }
  if (quoted) return InvalidArgumentError("line " + std::to_string(lineno) + ": unclosed quote");
  for (auto& f : out) {  // trim
    const size_t b = f.find_first_not_of(" \t"), e = f.find_last_not_of(" \t");
    f = b == std::string::npos ? "" : f.substr(b, e - b + 1);
  }
  return out;
}

StatusOr<std::vector<Row>> ParseManifest(const std::string& path, std::string_view text) {
  std::vector<Row> rows;
  std::map<std::string, int> col;
  const std::filesystem::path base = std::filesystem::path(path).parent_path();
  auto resolve = [&](const std::string& p) {
    return p.empty() || std::filesystem::path(p).is_absolute() ? p : (base / p).string();
  };
  size_t pos = 0;
  int lineno = 0;
  std::set<std::string> part_ids;
  while (pos < text.size()) {
    const size_t nl = std::min(text.find('\n', pos), text.size());
    const std::string line(text.substr(pos, nl - pos));
    pos = nl + 1;
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string::npos || line[0] == '#') continue;
    DELTAVOL_ASSIGN_OR_RETURN(auto fields, SplitCsv(line, lineno));
    const std::string where = path + ":" + std::to_string(lineno) + ": ";
    if (col.empty()) {
      for (size_t i = 0; i < fields.size(); ++i) {
        static const std::set<std::string> known = {"mesh", "scan", "part_id", "priority",
                                                    "settings"};
        if (!known.count(fields[i])) {
          return InvalidArgumentError(where + "unknown column '" + fields[i] +
                                      "' (mesh, scan, part_id, priority, settings)");
        }
        col[fields[i]] = static_cast<int>(i);
      }
      if (!col.count("mesh") || !col.count("scan")) {
        return InvalidArgumentError(where + "the header must name the mesh and scan columns");
      }
      continue;
    }
    if (fields.size() > col.size()) return InvalidArgumentError(where + "more fields than columns");
    auto get = [&](const char* name) {
      auto it = col.find(name);
      return it != col.end() && it->second < static_cast<int>(fields.size()) ? fields[it->second]
                                                                             : std::string();
    };
    Row r;
    r.line = lineno;
    r.mesh = resolve(get("mesh"));
    r.scan = resolve(get("scan"));
    r.settings = resolve(get("settings"));
    r.part_id = get("part_id").empty() ? "row-" + std::to_string(rows.size() + 1) : get("part_id");
    if (r.mesh.empty() || r.scan.empty())
      return InvalidArgumentError(where + "mesh and scan are required");
    if (r.part_id.find('/') != std::string::npos || r.part_id[0] == '.') {
      return InvalidArgumentError(where + "part_id '" + r.part_id + "' cannot be a folder name");
    }
    if (!part_ids.insert(r.part_id).second) {
      return InvalidArgumentError(where + "part_id '" + r.part_id + "' appears twice");
    }
    if (const std::string p = get("priority"); !p.empty()) {
      char* end = nullptr;
      const long v = std::strtol(p.c_str(), &end, 10);
      if (*end != '\0' || v < -100 || v > 100) {
        return InvalidArgumentError(where + "priority '" + p +
                                    "' is not an integer in [-100, 100]");
      }
      r.priority = static_cast<int>(v);
    }
    rows.push_back(std::move(r));
  }
  if (rows.empty()) return InvalidArgumentError(path + ": no rows");
  return rows;
}

struct Part {
  Row row;
  v1::Job job;
  Status error;  // submit failure (the job then has no id)
};

std::string Csv(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string ErrorOf(const Part& p) {
  if (!p.error.ok()) return p.error.ToString();
  return p.job.error().code() != 0 ? p.job.error().message() : "";
}

std::string SummaryCsv(const std::vector<Part>& parts) {
  std::string out =
      "part_id,job_id,state,volume_mm3,regions,excess_volume_mm3,excess_regions,"
      "registration_rms_mm,cached,error\n";
  char buf[256];
  for (const Part& p : parts) {
    const auto& r = p.job.result();
    std::snprintf(buf, sizeof(buf), ",%.6f,%d,%.6f,%d,%.6f,%s,", r.total_volume_mm3(), r.regions(),
                  r.total_excess_volume_mm3(), r.excess_regions(), r.registration_rms_mm(),
                  p.job.cached() ? "true" : "false");
    out += Csv(p.row.part_id) + "," + p.job.id() + "," +
           (p.error.ok() ? client::StateName(p.job.state()) : "NOT_SUBMITTED") + buf +
           Csv(ErrorOf(p)) + "\n";
  }
  return out;
}

std::string SummaryJson(const std::vector<Part>& parts, int uploads, int reused) {
  JsonWriter w;
  w.BeginObject();
  w.Field("uploaded_files", static_cast<int64_t>(uploads));
  w.Field("reused_files", static_cast<int64_t>(reused));
  w.Key("parts");
  w.BeginArray();
  for (const Part& p : parts) {
    const auto& r = p.job.result();
    w.BeginObject();
    w.Field("part_id", p.row.part_id);
    w.Field("job_id", p.job.id());
    w.Field("state", p.error.ok() ? client::StateName(p.job.state()) : "NOT_SUBMITTED");
    w.Field("volume_mm3", r.total_volume_mm3());
    w.Field("regions", static_cast<int64_t>(r.regions()));
    w.Field("excess_volume_mm3", r.total_excess_volume_mm3());
    w.Field("excess_regions", static_cast<int64_t>(r.excess_regions()));
    w.Field("registration_rms_mm", r.registration_rms_mm());
    w.Field("cached", p.job.cached());
    w.Field("error", ErrorOf(p));
    w.EndObject();
  }
  w.EndArray();
  w.EndObject();
  return w.str() + "\n";
}

// Every file a row names exists, and its settings file reads and validates as `run` would read
// it: checked before uploading anything (a typo in row 90 should not cost 89 uploads).
Status CheckRows(const std::string& manifest, const std::vector<Row>& rows) {
  for (const Row& r : rows) {
    const std::string at = manifest + ":" + std::to_string(r.line) + ": ";
    for (const std::string& f : {r.mesh, r.scan, r.settings}) {
      if (!f.empty() && !std::filesystem::is_regular_file(f)) {
        return NotFoundError(at + f + ": no such file");
      }
    }
    if (!r.settings.empty()) {
      DELTAVOL_ASSIGN_OR_RETURN(io::FileContents text, io::ReadFile(r.settings, 64u << 20));
      pipeline::PipelineSettings s;
      Status st = pipeline::ReadSettingsJson(text.view(), &s);
      if (st.ok()) st = pipeline::ValidateSettings(s);
      if (!st.ok()) return InvalidArgumentError(at + r.settings + ": " + st.message());
    }
  }
  return OkStatus();
}

// One batch against one server: uploads (each file read and sent once), submits, follows.
class Batch {
 public:
  Batch(client::Client* c, const Args& args, Progress* progress, std::string id, std::string label)
      : c_(c), args_(args), progress_(progress), id_(std::move(id)), label_(std::move(label)) {}

  // Submits every row; a part whose input or submit fails is reported and kept with its error,
  // a server that is gone stops the batch (UNAVAILABLE, DEADLINE_EXCEEDED returned).
  StatusOr<std::vector<Part>> SubmitAll(const std::vector<Row>& rows) {
    std::vector<Part> parts;
    for (const Row& r : rows) {
      Part p;
      p.row = r;
      p.error = Submit(r, &p.job);
      if (!p.error.ok()) {
        if (p.error.code() == StatusCode::kUnavailable ||
            p.error.code() == StatusCode::kDeadlineExceeded) {
          return p.error;
        }
        std::fprintf(stderr, "deltavol batch: %s (line %d): %s\n", r.part_id.c_str(), r.line,
                     p.error.message().c_str());
      }
      parts.push_back(std::move(p));
    }
    return parts;
  }

  // Polls every job to the end, with one status line for the whole batch.
  Status FollowAll(std::vector<Part>* parts, double poll_s) {
    for (;;) {
      int finished = 0, failed = 0, running = 0, queued = 0;
      for (Part& p : *parts) {
        if (!p.error.ok()) {
          ++finished;
          ++failed;
          continue;
        }
        if (!client::IsFinished(p.job.state())) {
          DELTAVOL_ASSIGN_OR_RETURN(p.job, c_->Get(p.job.id()));
        }
        if (client::IsFinished(p.job.state())) {
          ++finished;
          failed += p.job.state() != v1::SUCCEEDED;
        } else {
          p.job.state() == v1::RUNNING ? ++running : ++queued;
        }
      }
      const int n = static_cast<int>(parts->size());
      v1::Job line;  // the overall progress, shown like a job's
      line.set_id("batch");
      line.set_progress(static_cast<double>(finished) / n);
      line.set_state(finished == n ? v1::SUCCEEDED : v1::RUNNING);
      line.set_stage(std::to_string(finished) + "/" + std::to_string(n) + " done, " +
                     std::to_string(failed) + " failed, " + std::to_string(running) + " running, " +
                     std::to_string(queued) + " queued");
      progress_->Job(line);
      if (finished == n) return OkStatus();
      std::this_thread::sleep_for(std::chrono::duration<double>(poll_s));
    }
  }

  int uploads() const { return uploads_; }
  int reused() const { return reused_; }

 private:
  StatusOr<v1::Digest> Upload(const std::string& path) {
    if (auto it = uploaded_.find(path); it != uploaded_.end()) {
      ++reused_;
      return it->second;
    }
    DELTAVOL_ASSIGN_OR_RETURN(io::FileContents data,
                              io::ReadFile(path, io::ReadSettings().max_file_bytes));
    bool sent = false;
    const std::string label = "upload " + std::filesystem::path(path).filename().string();
    DELTAVOL_ASSIGN_OR_RETURN(
        v1::Digest d,
        c_->Upload(
            data.view(), [&](int64_t done, int64_t total) { progress_->Bytes(label, done, total); },
            &sent));
    sent ? ++uploads_ : ++reused_;
    uploaded_[path] = d;
    return d;
  }

  Status Submit(const Row& r, v1::Job* job) {
    v1::SubmitRequest req;
    DELTAVOL_ASSIGN_OR_RETURN(*req.mutable_mesh(), Upload(r.mesh));
    DELTAVOL_ASSIGN_OR_RETURN(*req.mutable_scan(), Upload(r.scan));
    req.set_mesh_name(std::filesystem::path(r.mesh).filename().string());
    req.set_scan_name(std::filesystem::path(r.scan).filename().string());
    req.set_priority(r.priority);
    (*req.mutable_labels())["part_id"] = r.part_id;
    (*req.mutable_labels())["batch"] = label_;
    if (auto l = args_.Get("labels")) {
      DELTAVOL_RETURN_IF_ERROR(ParseLabels(*l, req.mutable_labels()));
    }
    if (!r.settings.empty()) {
      DELTAVOL_RETURN_IF_ERROR(ReadSettingsFile(r.settings, req.mutable_settings()));
    }
    req.set_request_id("batch-" + id_ + "-line-" + std::to_string(r.line));
    DELTAVOL_ASSIGN_OR_RETURN(*job, c_->Submit(req));
    return OkStatus();
  }

  client::Client* c_;
  const Args& args_;
  Progress* progress_;
  std::string id_, label_;
  std::map<std::string, v1::Digest> uploaded_;  // path -> digest
  int uploads_ = 0, reused_ = 0;
};

// The outputs of the succeeded parts under --out/<part_id>, the summary (--summary, or
// --out/summary.csv; JSON for a .json path) and stdout; the exit code.
int Finish(client::Client* c, const Args& args, const Batch& batch,
           const std::vector<Part>& parts) {
  const bool json = args.Has("json");
  const auto out = args.Get("out");
  if (out) {
    for (const Part& p : parts) {
      if (!p.error.ok() || p.job.state() != v1::SUCCEEDED) continue;
      auto files = c->FetchOutputs(p.job, (std::filesystem::path(*out) / p.row.part_id).string());
      if (!files.ok()) return FailRemote("batch", files.status());
    }
  }
  const std::string summary_path = args.Get("summary").value_or(out ? *out + "/summary.csv" : "");
  const std::string summary_json = SummaryJson(parts, batch.uploads(), batch.reused());
  if (!summary_path.empty()) {
    const bool as_json =
        summary_path.size() >= 5 && summary_path.compare(summary_path.size() - 5, 5, ".json") == 0;
    const Status st = io::WriteFileAtomic(summary_path, as_json ? summary_json : SummaryCsv(parts));
    if (!st.ok()) return Fail("batch", st);
    if (!json) std::fprintf(stderr, "summary: %s\n", summary_path.c_str());
  }
  if (json) {
    std::fputs(summary_json.c_str(), stdout);
  } else if (summary_path.empty()) {
    std::fputs(SummaryCsv(parts).c_str(), stdout);
  }
  for (const Part& p : parts) {
    if (!p.error.ok()) return ExitCodeOf(p.error);  // already reported above
    if (p.job.state() != v1::SUCCEEDED) return JobExit(p.job);
  }
  return kExitOk;
}

}  // namespace

int RunBatch(const std::vector<std::string>& argv) {
  int exit;
  auto args = ParseRemote(argv, kHelp, {"out", "summary", "labels", "poll"}, {}, &exit, 1);
  if (!args.ok()) return Fail("batch", args.status());
  if (exit >= 0) return exit;
  if (args->positional().size() != 1) {
    return Fail("batch", InvalidArgumentError("usage: deltavol batch MANIFEST.csv (see --help)"));
  }
  const std::string manifest = args->positional()[0];
  auto text = io::ReadFile(manifest, 64u << 20);
  if (!text.ok()) return Fail("batch", text.status());
  auto rows = ParseManifest(manifest, text->view());
  if (!rows.ok()) return Fail("batch", rows.status());
  auto poll = args->GetDouble("poll", 0.5);
  if (!poll.ok() || !(*poll > 0)) return Fail("batch", InvalidArgumentError("--poll must be > 0"));
  if (Status st = CheckRows(manifest, *rows); !st.ok()) return Fail("batch", st);
  auto c = Connect(*args);
  if (!c.ok()) return Fail("batch", c.status());
  const bool json = args->Has("json");
  Progress progress(json);
  Batch batch(c->get(), *args, &progress, digest::Sha256Hex(text->view()).substr(0, 16),
              std::filesystem::path(manifest).filename().string());
  auto parts = batch.SubmitAll(*rows);
  if (!parts.ok()) return FailRemote("batch", parts.status());
  if (!json) {
    std::fprintf(stderr, "batch: %zu part(s) submitted; %d file(s) uploaded, %d reused\n",
                 parts->size(), batch.uploads(), batch.reused());
  }
  if (Status st = batch.FollowAll(&*parts, *poll); !st.ok()) return FailRemote("batch", st);
  return Finish(c->get(), args.value(), batch, *parts);
}

}  // namespace deltavol::cli
