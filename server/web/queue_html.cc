#include "web/queue_html.h"

#include <google/protobuf/util/time_util.h>

#include <cmath>
#include <cstdio>
#include <map>

#include "pipeline/report_html.h"

namespace deltavol::server {
namespace {

using pipeline::HtmlEscape;

using google::protobuf::util::TimeUtil;

constexpr char kStyle[] = R"(<style>
body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;color:#222}
h1{font-size:1.3em;margin:0 0 .6em}
table{border-collapse:collapse;width:100%}
th,td{padding:.3em .6em;border-bottom:1px solid #ddd;text-align:left;vertical-align:top}
th{background:#f4f4f4}
td.n{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
td code,td.t{white-space:nowrap}
td.e{max-width:28em;color:#444}
.state{font-weight:600}
.QUEUED{color:#555}.RUNNING{color:#0b5cad}.SUCCEEDED{color:#1a7f37}
.FAILED{color:#b42318}.CANCELLED{color:#8a6d00}
.bar{display:inline-block;width:6em;height:.7em;background:#e6e6e6;vertical-align:middle}
.bar span{display:block;height:100%;background:#0b5cad}
.label{display:inline-block;background:#eef;border-radius:3px;padding:0 .3em;margin:0 .2em .1em 0}
nav a{margin-right:.8em}
footer{margin-top:1.5em;color:#777;font-size:.9em}
code{font-size:.95em}
</style>)";

std::string Seconds(double s) {
  char buf[32];
  if (s < 0) return "";
  if (s < 60) {
    std::snprintf(buf, sizeof buf, "%.1f s", s);
  } else if (s < 3600) {
    std::snprintf(buf, sizeof buf, "%d min %02d s", static_cast<int>(s / 60),
                  static_cast<int>(std::fmod(s, 60)));
  } else {
    std::snprintf(buf, sizeof buf, "%d h %02d min", static_cast<int>(s / 3600),
                  static_cast<int>(std::fmod(s / 60, 60)));
  }
  return buf;
}

bool Set(const google::protobuf::Timestamp& t) { return t.seconds() != 0 || t.nanos() != 0; }

int64_t Ms(const google::protobuf::Timestamp& t) { return TimeUtil::TimestampToMilliseconds(t); }

// "2026-12-22 09:10:44" UTC.
std::string When(const google::protobuf::Timestamp& t) {
  if (!Set(t)) return "";
  std::string s = TimeUtil::ToString(t);  // RFC 3339
  if (s.size() >= 19) s = s.substr(0, 10) + " " + s.substr(11, 8);
  return s;
}

// Queued for (create to start, or to now while queued) and ran for (start to finish or now).
void Durations(const v1::Job& job, int64_t now_ms, std::string* waited, std::string* ran) {
  const int64_t created = Ms(job.create_time());
  if (Set(job.start_time())) {
    *waited = Seconds((Ms(job.start_time()) - created) / 1000.0);
    const int64_t end = Set(job.finish_time()) ? Ms(job.finish_time()) : now_ms;
    *ran = Seconds((end - Ms(job.start_time())) / 1000.0);
  } else if (job.state() == v1::QUEUED) {
    *waited = Seconds((now_ms - created) / 1000.0);
  }
}

std::string Page(const std::string& title, const std::string& body, int refresh_s) {
  std::string out = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">";
  if (refresh_s > 0) {
    out += "<meta http-equiv=\"refresh\" content=\"" + std::to_string(refresh_s) + "\">";
  }
  out += "<title>" + HtmlEscape(title) + "</title>" + kStyle + "</head><body>\n" + body +
         "</body></html>\n";
  return out;
}

std::string Labels(const v1::SubmitRequest& r) {
  // Sorted by key: a map's order is not defined.
  std::map<std::string, std::string> sorted(r.labels().begin(), r.labels().end());
  std::string out;
  for (const auto& [k, v] : sorted) {
    out += "<span class=\"label\">" + HtmlEscape(k) + "=" + HtmlEscape(v) + "</span>";
  }
  return out;
}

std::string StateCell(const v1::Job& job) {
  const std::string state = v1::JobState_Name(job.state());
  std::string out = "<span class=\"state " + state + "\">" + state + "</span>";
  if (job.state() == v1::RUNNING) {
    char pct[16];
    std::snprintf(pct, sizeof pct, "%.0f", 100 * std::clamp(job.progress(), 0.0, 1.0));
    out += "<br>" + HtmlEscape(job.stage()) +
           " <span class=\"bar\"><span style=\"width:" + std::string(pct) + "%\"></span></span> " +
           pct + " %";
  }
  if (job.cached()) out += "<br>from cache";
  return out;
}

bool HasOutput(const v1::Job& job, const std::string& name) {
  for (const auto& o : job.result().outputs()) {
    if (o.name() == name) return true;
  }
  return false;
}

std::string OutputLink(const v1::Job& job, const std::string& name) {
  return "<a href=\"/jobs/" + HtmlEscape(job.id()) + "/outputs/" + HtmlEscape(name) + "\">" +
         HtmlEscape(name) + "</a>";
}

}  // namespace

std::string RenderQueue(const QueueView& v) {
  std::string body = "<h1>deltavol queue</h1>\n<nav>";
  for (const char* s : {"", "QUEUED", "RUNNING", "SUCCEEDED", "FAILED", "CANCELLED"}) {
    const std::string name = *s ? s : "all";
    const std::string href = *s ? std::string("/?state=") + s : "/";
    if (v.state_filter == s) {
      body += "<b>" + name + "</b> ";
    } else {
      body += "<a href=\"" + href + "\">" + name + "</a>";
    }
  }
  body += "</nav>\n";
  if (!v.label_filter.empty()) body += "<p>label " + HtmlEscape(v.label_filter) + "</p>\n";
  body +=
      "<table id=\"jobs\"><thead><tr><th>job</th><th>state</th><th>priority</th>"
      "<th>labels</th><th>mesh / scan</th><th>created (UTC)</th><th>waited</th>"
      "<th>ran</th><th>attempt</th><th>delta volume</th><th>links</th></tr></thead><tbody>\n";
  for (const v1::Job& job : v.jobs) {
    std::string waited, ran;
    Durations(job, v.now_unix_ms, &waited, &ran);
    const std::string id = HtmlEscape(job.id());
    body += "<tr id=\"" + id + "\"><td><a href=\"/jobs/" + id + "\"><code>" + id +
            "</code></a></td><td>" + StateCell(job) + "</td><td class=\"n\">" +
            std::to_string(job.request().priority()) + "</td><td>" + Labels(job.request()) +
            "</td><td>" + HtmlEscape(job.request().mesh_name()) + "<br>" +
            HtmlEscape(job.request().scan_name()) + "</td><td class=\"t\">" +
            When(job.create_time()) + "</td><td class=\"n\">" + waited + "</td><td class=\"n\">" +
            ran + "</td><td class=\"n\">" + std::to_string(job.attempt()) + "</td>";
    body += job.state() == v1::SUCCEEDED ? "<td class=\"n\">" : "<td class=\"e\">";
    if (job.state() == v1::SUCCEEDED) {
      char vol[64];
      std::snprintf(vol, sizeof vol, "%.3f mm&sup3;<br>%d region(s)",
                    job.result().total_volume_mm3(), job.result().regions());
      body += vol;
    } else if (job.state() == v1::FAILED || job.state() == v1::CANCELLED) {
      body += HtmlEscape(job.error().message().substr(0, 120));
    }
    body += "</td><td>";
    if (HasOutput(job, "report.html")) body += OutputLink(job, "report.html") + " ";
    if (HasOutput(job, "report.json")) body += OutputLink(job, "report.json") + " ";
    if (job.result().outputs_size() > 0) {
      body += "<a href=\"/jobs/" + id + "#outputs\">" +
              std::to_string(job.result().outputs_size()) + " files</a>";
    }
    body += "</td></tr>\n";
  }
  body += "</tbody></table>\n";
  if (v.jobs.empty()) body += "<p>No jobs.</p>\n";
  if (v.more) body += "<p>Older jobs are not listed (see <code>deltavol list</code>).</p>\n";
  body += "<footer>" + HtmlEscape(v.version) + " &middot; read-only";
  if (v.refresh_s > 0) body += " &middot; reloads every " + std::to_string(v.refresh_s) + " s";
  body += "</footer>\n";
  return Page("deltavol queue", body, v.refresh_s);
}

std::string RenderJob(const v1::Job& job, int64_t now_unix_ms) {
  const std::string id = HtmlEscape(job.id());
  std::string waited, ran;
  Durations(job, now_unix_ms, &waited, &ran);
  std::string body = "<p><a href=\"/\">&larr; queue</a></p><h1>job <code>" + id + "</code></h1>\n";
  body += "<table><tbody>\n";
  auto row = [&](const std::string& k, const std::string& html) {
    body += "<tr><th>" + k + "</th><td>" + html + "</td></tr>\n";
  };
  row("state", StateCell(job));
  row("mesh", HtmlEscape(job.request().mesh_name()) + " <code>" +
                  HtmlEscape(job.request().mesh().hash().substr(0, 16)) + "</code>");
  row("scan", HtmlEscape(job.request().scan_name()) + " <code>" +
                  HtmlEscape(job.request().scan().hash().substr(0, 16)) + "</code>");
  row("priority", std::to_string(job.request().priority()));
  row("labels", Labels(job.request()));
  row("submitted by", HtmlEscape(job.submitted_by()));
  row("created (UTC)", When(job.create_time()));
  row("started (UTC)", When(job.start_time()));
  row("finished (UTC)", When(job.finish_time()));
  row("waited", waited);
  row("ran", ran);
  row("attempt", std::to_string(job.attempt()));
  row("request id", "<code>" + HtmlEscape(job.trace().request_id()) + "</code>");
  row("traceparent", "<code>" + HtmlEscape(job.trace().traceparent()) + "</code>");
  if (job.cached())
    row("cached from", "<a href=\"/jobs/" + HtmlEscape(job.cached_from()) + "\">" +
                           HtmlEscape(job.cached_from()) + "</a>");
  if (job.has_error() && !job.error().message().empty()) {
    row("error", HtmlEscape(job.error().message()));
  }
  if (job.state() == v1::SUCCEEDED) {
    char vol[96];
    std::snprintf(vol, sizeof vol, "%.4f mm&sup3; in %d region(s); excess %.4f mm&sup3;",
                  job.result().total_volume_mm3(), job.result().regions(),
                  job.result().total_excess_volume_mm3());
    row("delta volume", vol);
  }
  body += "</tbody></table>\n";
  if (job.result().warnings_size() > 0) {
    body += "<h2>warnings</h2><ul>\n";
    for (const auto& w : job.result().warnings()) body += "<li>" + HtmlEscape(w) + "</li>\n";
    body += "</ul>\n";
  }
  if (job.result().outputs_size() > 0) {
    body += "<h2 id=\"outputs\">outputs</h2><ul>\n";
    for (const auto& o : job.result().outputs()) {
      body += "<li>" + OutputLink(job, o.name()) + " (" + std::to_string(o.digest().size_bytes()) +
              " bytes)</li>\n";
    }
    body += "</ul>\n";
  }
  const bool live = job.state() == v1::QUEUED || job.state() == v1::RUNNING;
  return Page("deltavol job " + job.id(), body, live ? 5 : 0);
}

std::string RenderError(int code, const std::string& message) {
  return Page("deltavol: " + std::to_string(code),
              "<p><a href=\"/\">&larr; queue</a></p><h1>" + std::to_string(code) + "</h1><p>" +
                  HtmlEscape(message) + "</p>\n",
              0);
}

}  // namespace deltavol::server
